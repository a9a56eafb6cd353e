// Tiling (paper III.B.1, "non-destructive grid partition"): a regular grid of tiles on the source
// image, each projected with the coarse H onto the reference, and matching tiles cut from both.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/geometry/homography.h"

namespace mapglue {

struct TileOptions {
  int tile_size = 512;  // side of the L and R tiles
  int stride = 512;     // grid step on the source image (< tile_size: overlapping tiles)
  int margin = 0;       // source pixels left out along every border before the grid starts
  // A pixel is "empty" (nodata, black border) when all its channels are <= empty_level; a tile
  // with a larger fraction of empty pixels in L or R is skipped.
  int empty_level = 0;
  double max_empty_fraction = 0.5;
  void Check() const;
};

// One cell of the grid. The source tile is the axis-aligned square at the grid position; the
// reference tile is the axis-aligned square of the same size centred (to the nearest pixel) on
// the projection of the source tile's centre, so neither image is resampled.
struct TilePlan {
  int index = 0;  // row-major over the whole grid, skipped cells included (stable across runs)
  int row = 0, col = 0;
  cv::Rect src_rect, ref_rect;
  Homography H_tile = Homography::eye();  // R tile pixels from L tile pixels: T_ref^-1 H T_src
  bool inside = true;                     // false when the reference tile leaves the reference image
};

// The grid on a source image of `src_size` with H_ref_from_src onto a reference of `ref_size`.
std::vector<TilePlan> PlanTiles(const cv::Size& src_size, const cv::Size& ref_size, const Homography& H_ref_from_src,
                                const TileOptions& options = {});

// The tile homography H_tile = T(-ref.tl) H T(src.tl).
Homography TileHomography(const Homography& H_ref_from_src, const cv::Point& src_origin, const cv::Point& ref_origin);

// Fraction of pixels whose channels are all <= empty_level.
double EmptyFraction(const cv::Mat& rgb, int empty_level);

}  // namespace mapglue
