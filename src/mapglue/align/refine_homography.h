// Dense refinement of a homography between two images of different modalities (map vs photo, NIR
// vs visible, ...): a rough H_1_from_0 from feature matching (typically 1-5 px off) is polished by
// aligning the two images' structure features (align/structure.h) directly, pixel by pixel, coarse
// to fine. An acceptance test keeps the input whenever the refinement cannot show it did better.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/geometry/homography.h"

namespace mapglue {

enum class RobustLoss { kHuber, kTukey };

struct RefineHomographyOptions {
  // Pyramid: `levels` scales a factor 2 apart, the finest the input's (3: 1/4, 1/2, 1). A coarse
  // level whose images would have a side shorter than `min_level_side` px is skipped.
  int levels = 3;
  int min_level_side = 96;
  int max_iterations = 30;    // Levenberg-Marquardt iterations per level
  double converge_px = 0.01;  // a level stops when an update moves image0's corners less (level px)
  // StructureFeatures' parameters (at every level, in that level's pixels).
  double feature_sigma = 0.7;
  double feature_blur = 1.0;
  // Pixels of image0 whose feature norm |F0| is below this are not sampled (no structure).
  double min_structure = 0.05;
  int max_samples = 20000;  // per level, spread evenly over the structured pixels of image0
  int min_samples = 500;    // fewer usable samples at the finest level: refused (too little structure)
  // Robust weights of the per-sample residual norm |F1(H x) - F0(x)| (features are of norm <= 1).
  RobustLoss loss = RobustLoss::kTukey;
  double loss_scale = 0.5;  // Huber's k or Tukey's c
  // Acceptance (see RefineHomography).
  double min_gain = 0.0;       // the refined score must exceed the input's by at least this
  double min_score = 0.05;     // ... and be at least this (unrelated images score ~0)
  double max_update_px = 8.0;  // larger mean corner moves are refused
  double min_overlap = 0.25;   // overlap fraction (of the better covered image) needed
  // Refine only the 6 parameters of an affine map (the input must be affine; the result is).
  bool affine = false;
  void Check() const;
};

struct RefineHomographyResult {
  Homography H = Homography::eye();  // the refined H_1_from_0, or the input when not accepted
  bool accepted = false;
  std::string reason;  // why the input was kept ("" when accepted)
  // True when the input was kept only because the refined H did not score better: the input is
  // already as good as the optimum the refinement found (every other check passed).
  bool no_gain = false;
  int iterations = 0;   // Levenberg-Marquardt iterations, all levels
  int num_samples = 0;  // samples used at the finest level (valid at the final H)
  // Zero-mean NCC of the structure features over the common overlap at full resolution, for the
  // input H and for the refined one (the latter 0 when the refinement stopped before scoring).
  double score_before = 0;
  double score_after = 0;
  double update_px = 0;  // mean corner shift (image0's corners) from the input H to the refined one
  double overlap = 0;    // overlap fraction under the input H
};

// Refines `H_1_from_0` (image0 pixels -> image1 pixels) by minimising, over the 8 parameters of
// H, the robust sum over sampled structured pixels x of image0 of |F1(H x) - F0(x)|^2, where F0,
// F1 are the images' StructureFeatures. Levenberg-Marquardt with iteratively reweighted least
// squares; the update composes on the right in normalised image0 coordinates, its Jacobian the
// mean of the two images' feature gradients (ESM, which converges in fewer iterations than plain
// Gauss-Newton). Samples whose H x falls outside image1 (less a border guard) are left out. Only
// image0's structure is sampled: with a map and a photo, the map as image0 samples real edges only.
//
// Acceptance. The refined H replaces the input only when all of these hold:
//   - the optimisation ran: enough samples (`min_samples`), a well-conditioned normal matrix
//     (a single straight edge, say, leaves a direction unconstrained: "degenerate"), finite result;
//   - overlap fraction >= `min_overlap` for the input and the refined H;
//   - mean corner move <= `max_update_px` (large jumps are more likely a wrong basin than a fix);
//   - score: the zero-mean normalised cross-correlation of F0 and F1 warped by H (both channels,
//     full resolution, over the pixels that overlap under both Hs, so the two scores compare like
//     with like) is >= score(input) + `min_gain` and >= `min_score`.
// Otherwise the result holds the input H, accepted = false and the reason. The NCC is independent
// of the loss being minimised (no robust weights, all overlapping pixels, structured or not, full
// resolution), so it is a fair judge of whether the images agree better: refinement never returns
// a pose whose features correlate worse than the input's.
//
// The optimum is where the two images' structure agrees best. Where one modality has edges the
// other lacks next to shared ones (building shadows in a photo, not in the map) it can sit a
// fraction of a pixel to a pixel from the geometric truth, and the score agrees with the loss there.
//
// Throws Error for empty images or bad options; never for images that merely fail to align.
// Images: gray or RGB (as StructureFeatures), any sizes.
RefineHomographyResult RefineHomography(const cv::Mat& image0, const cv::Mat& image1, const Homography& H_1_from_0,
                                        const RefineHomographyOptions& options = {});

// The acceptance score alone: zero-mean NCC of the feature fields F0 and F1 (CV_32FC2, e.g. from
// StructureFeatures), F1 warped into image0 by H_1_from_0 (bilinear), over the pixels of image0
// that map at least `guard` px inside image1. 0 when fewer than 16 pixels overlap or a field is
// constant there. *count (optional): the pixels used.
double StructureScore(const cv::Mat& F0, const cv::Mat& F1, const Homography& H_1_from_0, int guard = 1,
                      int* count = nullptr, const cv::Mat& valid0 = cv::Mat(), const cv::Mat& valid1 = cv::Mat());

// The same score for several homographies at once, each over the pixels of image0 that every one
// of them maps inside image1 (so the scores compare like with like). All 0 when one is not finite.
// valid0, valid1 (CV_8UC1 of the fields' sizes, 0 = nodata; empty: all data): pixels of image0
// that are nodata, or that map onto nodata of image1 (nearest pixel), are left out too.
std::vector<double> StructureScores(const cv::Mat& F0, const cv::Mat& F1, const std::vector<Homography>& Hs_1_from_0,
                                    int guard = 1, int* count = nullptr, const cv::Mat& valid0 = cv::Mat(),
                                    const cv::Mat& valid1 = cv::Mat());

// The translation t (image1 pixels, |t.x|, |t.y| <= radius) for which Translation(t) * H_1_from_0
// aligns the two images' structure best: the integer shift of the highest StructureScores
// (StructureFeatures at RefineHomographyOptions' default feature_sigma and feature_blur, 0.7 and
// 1; every candidate scored over the same pixels), moved to a fraction of a pixel by a parabola
// through its neighbours along x and along y (kept on the grid at the search's edge). For ground truths that are off by a few pixels (SRIF Optical-Map is
// about 2 px off vertically, ../shared/data/README.md). (0, 0) when no shift scores above 0.
// Images: gray or RGB (as StructureFeatures); throws Error for empty ones or radius < 1.
cv::Point2d BestShift(const cv::Mat& image0, const cv::Mat& image1, const Homography& H_1_from_0, int radius);

}  // namespace mapglue
