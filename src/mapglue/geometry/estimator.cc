#include "mapglue/geometry/estimator.h"

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>

#include "mapglue/core/error.h"

namespace mapglue {

void RansacOptions::Check() const {
  Require(threshold > 0, "RANSAC threshold must be > 0 px, got ", threshold);
  Require(max_iterations > 0, "RANSAC iterations must be > 0, got ", max_iterations);
  Require(confidence > 0 && confidence < 1, "RANSAC confidence must be in (0, 1), got ", confidence);
  Require(sampler == "uniform" || sampler == "prosac", "RANSAC sampler must be uniform or prosac, got '", sampler,
          "'");
}

namespace {

HomographyResult Failed(size_t num_matches, std::string why) {
  HomographyResult r;
  r.num_matches = static_cast<int>(num_matches);
  r.inliers.assign(num_matches, false);
  r.failure = std::move(why);
  return r;
}

cv::UsacParams MakeUsacParams(const RansacOptions& options) {
  cv::UsacParams p;  // settings of OpenCV's USAC_MAGSAC preset, with the caller's budget
  p.threshold = options.threshold;
  p.maxIterations = options.max_iterations;
  p.confidence = options.confidence;
  p.randomGeneratorState = options.seed;
  p.score = cv::SCORE_METHOD_MAGSAC;
  p.sampler = options.sampler == "prosac" ? cv::SAMPLING_PROSAC : cv::SAMPLING_UNIFORM;
  p.loMethod = cv::LOCAL_OPTIM_SIGMA;
  p.loSampleSize = 75;
  p.loIterations = 15;
  p.neighborsSearch = cv::NEIGH_GRID;
  p.isParallel = false;
  return p;
}

// The estimate over the matches in the order given (PROSAC reads them first to last).
HomographyResult EstimateInOrder(const std::vector<cv::Point2f>& points0, const std::vector<cv::Point2f>& points1,
                                 const RansacOptions& options) {
  const size_t n = points0.size();
  if (n < 4) return Failed(n, "fewer than 4 matches (" + std::to_string(n) + ")");
  for (size_t i = 0; i < n; ++i)
    if (!std::isfinite(points0[i].x) || !std::isfinite(points0[i].y) || !std::isfinite(points1[i].x) ||
        !std::isfinite(points1[i].y))
      return Failed(n, "non-finite match coordinates");

  cv::Mat mask, h;
  try {
    h = cv::findHomography(points0, points1, mask, MakeUsacParams(options));
  } catch (const cv::Exception& e) {
    return Failed(n, std::string("OpenCV failed: ") + e.what());
  }
  if (h.empty()) return Failed(n, "no homography found");
  HomographyResult r;
  h.convertTo(h, CV_64F);
  r.H = Normalize(Homography(h.ptr<double>()));
  const double det = cv::determinant(r.H);
  if (!IsFinite(r.H) || std::abs(det) < 1e-8 || std::abs(det) > 1e8) return Failed(n, "degenerate homography");
  r.num_matches = static_cast<int>(n);
  r.inliers.assign(n, false);
  for (size_t i = 0; i < n && !mask.empty(); ++i) r.inliers[i] = mask.at<uchar>(static_cast<int>(i)) != 0;
  for (bool b : r.inliers) r.num_inliers += b;
  if (r.num_inliers < 4) return Failed(n, "fewer than 4 inliers");
  r.residual_px = InlierResidual(r.H, points0, points1, r.inliers);
  r.success = true;
  return r;
}

}  // namespace

double InlierResidual(const Homography& H, const std::vector<cv::Point2f>& points0,
                      const std::vector<cv::Point2f>& points1, const std::vector<bool>& inliers) {
  double sum = 0;
  int count = 0;
  for (size_t i = 0; i < points0.size() && i < inliers.size(); ++i) {
    if (!inliers[i]) continue;
    const cv::Point2d d = Project(H, cv::Point2d(points0[i])) - cv::Point2d(points1[i]);
    sum += d.dot(d), ++count;
  }
  return count ? std::sqrt(sum / count) : 0.0;
}

HomographyResult EstimateHomography(const std::vector<cv::Point2f>& points0, const std::vector<cv::Point2f>& points1,
                                    const RansacOptions& options, const std::vector<float>& scores) {
  options.Check();
  Require(points0.size() == points1.size(), "EstimateHomography: ", points0.size(), " points0 but ", points1.size(),
          " points1");
  Require(options.sampler != "prosac" || scores.size() == points0.size(), "EstimateHomography: the prosac sampler ",
          "needs one score per match (", scores.size(), " scores for ", points0.size(), " matches)");
  if (options.sampler != "prosac") return EstimateInOrder(points0, points1, options);
  // Most confident first; the inlier flags go back in the caller's order.
  const size_t n = points0.size();
  std::vector<size_t> order(n);
  for (size_t i = 0; i < n; ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return scores[a] > scores[b]; });
  std::vector<cv::Point2f> s0(n), s1(n);
  for (size_t i = 0; i < n; ++i) s0[i] = points0[order[i]], s1[i] = points1[order[i]];
  HomographyResult r = EstimateInOrder(s0, s1, options);
  std::vector<bool> flags(n, false);
  for (size_t i = 0; i < n; ++i) flags[order[i]] = r.inliers[i];
  r.inliers = std::move(flags);
  return r;
}

}  // namespace mapglue
