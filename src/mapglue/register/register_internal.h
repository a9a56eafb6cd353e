// Internal to the Registrar's sources (register.cc, coarse_search.cc, fine_tiles.cc,
// report_json.cc): the coarse try and the pixel-geometry helpers they share.
#pragma once

#include <limits>
#include <opencv2/core.hpp>
#include <vector>

#include "mapglue/geometry/homography.h"
#include "mapglue/register/register.h"

namespace mapglue {

// A coarse match found by one attempt, and what its images were read at.
struct Registrar::CoarseTry {
  MatchResult match;
  double log10_nfa = std::numeric_limits<double>::infinity();
  double src_scale = 1, ref_scale = 1;  // matched px per SRC / REF px
  bool reduced = false;                 // SRC or REF seen reduced or in part: the fine stage has work
};

namespace register_internal {

// sqrt |det J| of H at p: REF pixels per SRC pixel there.
double LocalScale(const Homography& h, const cv::Point2d& p);

// The pixel rectangle covering `points` (pixel centres), widened by `margin`.
cv::Rect BoundingRect(const std::vector<cv::Point2d>& points, double margin);

// The rectangle's border sampled (corners and edge points), in order around it (a polygon): its
// footprint under a model.
std::vector<cv::Point2d> Outline(const cv::Rect2d& r, int per_side = 4);

// Pixel-centre extent of the pixels in `r` (corners at -0.5 and size - 0.5).
cv::Rect2d Extent(const cv::Rect& r);

// The grid x grid lattice of cell centres over `r`.
std::vector<cv::Point2d> Lattice(const cv::Rect& r, int grid);

bool Inside(const cv::Point2d& p, const cv::Size& size);

// LoadOptions::max_side that reads `window` at `scale` (0: full resolution).
int MaxSideFor(const cv::Rect& window, double scale);

// The power of two nearest `x` in log scale (x > 0).
double NearestPowerOfTwo(double x);

// Windows of side 2g every g px along a length: their origins (the last reaching the end).
std::vector<int> GridOrigins(int length, int g);

}  // namespace register_internal
}  // namespace mapglue
