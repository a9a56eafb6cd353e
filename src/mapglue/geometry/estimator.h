// Robust homography estimation over OpenCV's USAC framework (MAGSAC++ scoring).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/geometry/homography.h"

namespace mapglue {

struct RansacOptions {
  double threshold = 1.5;      // inlier threshold in pixels (paper: 1.5)
  int max_iterations = 10000;  // paper: 10,000
  double confidence = 0.9999;  // paper: 0.9999
  int seed = 0;                // USAC's random generator state (same seed, same result)
  // "uniform": minimal samples drawn uniformly; "prosac": drawn from the most confident matches
  // first (PROSAC; needs the matches' scores, higher = more confident).
  std::string sampler = "uniform";
  // Final robust refit (0 = off): the consensus model is polished by iteratively reweighted
  // least squares over ALL matches, Tukey's biweight on the reprojection error with this scale in
  // px (matches beyond it get weight 0). MAGSAC++ at 1.5 px fits a small subset when the matches
  // carry a few px of noise (keypoints on a lattice, cross-modal offsets); the refit averages
  // every match that agrees within the scale. Inliers are then counted under the refit H.
  double refit_scale = 0;
  // The model fitted: "homography" (8 parameters; the paper's) or "affine" (6; the last row of H
  // is 0 0 1). Orthorectified imagery, maps and satellite scenes are related by affine maps, and
  // with matches a few px noisy the two extra parameters of a homography mostly fit the noise:
  // on the validation pairs the affine model halves the median corner error (bench_estimator).
  std::string model = "homography";
  void Check() const;
};

// The outcome of one estimate. On failure H is the identity, inliers are all false and `failure`
// says why (too few matches, no model found, degenerate model).
struct HomographyResult {
  bool success = false;
  Homography H = Homography::eye();  // maps points0 to points1
  std::vector<bool> inliers;         // [M], one flag per input match
  int num_matches = 0;
  int num_inliers = 0;
  double residual_px = 0;  // The refit alone: IRLS from `start` over all matches, Tukey weights of scale `scale` px, on the
// 8 parameters of H (or the 6 of an affine map when `affine`; `start` must then be affine) with
// coordinates normalised per image. Returns `start` when fewer than 8 matches get a weight or the
// normal equations are singular.
Homography RefitHomography(const Homography& start, const std::vector<cv::Point2f>& points0,
                           const std::vector<cv::Point2f>& points1, double scale, int iterations = 20,
                           bool affine = false);

// RMS of |H p0 - p1| over the inliers (0 on failure)
  std::string failure;
};

// Estimates H with points1 ~ H points0. Fewer than 4 matches, an exception inside OpenCV, a
// non-finite or (nearly) singular H are failed results, never a crash or NaN.
// `scores` (one per match, or empty) orders the matches for the PROSAC sampler.
HomographyResult EstimateHomography(const std::vector<cv::Point2f>& points0, const std::vector<cv::Point2f>& points1,
                                    const RansacOptions& options = {}, const std::vector<float>& scores = {});

// The refit alone: IRLS from `start` over all matches, Tukey weights of scale `scale` px, on the
// 8 parameters of H (or the 6 of an affine map when `affine`; `start` must then be affine) with
// coordinates normalised per image. Returns `start` when fewer than 8 matches get a weight or the
// normal equations are singular.
Homography RefitHomography(const Homography& start, const std::vector<cv::Point2f>& points0,
                           const std::vector<cv::Point2f>& points1, double scale, int iterations = 20,
                           bool affine = false);

// RMS of |H p0 - p1| over the flagged matches (0 when none is flagged).
double InlierResidual(const Homography& H, const std::vector<cv::Point2f>& points0,
                      const std::vector<cv::Point2f>& points1, const std::vector<bool>& inliers);

}  // namespace mapglue
