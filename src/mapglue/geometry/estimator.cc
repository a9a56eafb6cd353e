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
  Require(model == "homography" || model == "affine", "RANSAC model must be homography or affine, got '", model,
          "'");
  Require(refit_scale >= 0 && std::isfinite(refit_scale), "RANSAC refit scale must be >= 0 px (0 = off), got ",
          refit_scale);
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

  const bool affine = options.model == "affine";
  cv::Mat mask, h;
  try {
    h = affine ? cv::estimateAffine2D(points0, points1, mask, MakeUsacParams(options))
               : cv::findHomography(points0, points1, mask, MakeUsacParams(options));
  } catch (const cv::Exception& e) {
    return Failed(n, std::string("OpenCV failed: ") + e.what());
  }
  if (h.empty()) return Failed(n, affine ? "no affine map found" : "no homography found");
  HomographyResult r;
  h.convertTo(h, CV_64F);
  if (affine) {
    const double* a = h.ptr<double>();
    r.H = Homography(a[0], a[1], a[2], a[3], a[4], a[5], 0, 0, 1);
  } else {
    r.H = Normalize(Homography(h.ptr<double>()));
  }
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

// Similarity that centres points on their mean and scales their RMS distance to sqrt(2).
cv::Matx33d Normaliser(const std::vector<cv::Point2f>& p) {
  cv::Point2d mean(0, 0);
  for (const auto& q : p) mean += cv::Point2d(q);
  mean *= 1.0 / std::max<size_t>(1, p.size());
  double rms = 0;
  for (const auto& q : p) {
    const cv::Point2d d = cv::Point2d(q) - mean;
    rms += d.dot(d);
  }
  rms = std::sqrt(rms / std::max<size_t>(1, p.size()));
  const double s = rms > 1e-9 ? std::sqrt(2.0) / rms : 1.0;
  return {s, 0, -s * mean.x, 0, s, -s * mean.y, 0, 0, 1};
}

double Tukey(double r, double c) {
  if (r >= c) return 0;
  const double t = 1 - (r / c) * (r / c);
  return t * t;
}

// PROSAC: the matches most confident first; the inlier flags go back in the caller's order.
HomographyResult EstimateByScore(const std::vector<cv::Point2f>& points0, const std::vector<cv::Point2f>& points1,
                                 const RansacOptions& options, const std::vector<float>& scores) {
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

}  // namespace

Homography RefitHomography(const Homography& start, const std::vector<cv::Point2f>& points0,
                           const std::vector<cv::Point2f>& points1, double scale, int iterations, bool affine) {
  Require(points0.size() == points1.size(), "RefitHomography: ", points0.size(), " points0 but ", points1.size(),
          " points1");
  Require(scale > 0, "RefitHomography: scale must be > 0 px, got ", scale);
  if (points0.size() < 8) return start;
  const cv::Matx33d T0 = Normaliser(points0), T1 = Normaliser(points1);
  const double s1 = T1(0, 0);  // normalised units per pixel of image1
  std::vector<cv::Point2d> q0(points0.size()), q1(points1.size());
  for (size_t i = 0; i < points0.size(); ++i) {
    q0[i] = Project(T0, cv::Point2d(points0[i]));
    q1[i] = Project(T1, cv::Point2d(points1[i]));
  }
  Homography Hn = Normalize(T1 * start * Invert(T0));
  if (!IsFinite(Hn)) return start;
  for (int it = 0; it < iterations; ++it) {
    cv::Matx<double, 8, 8> A = cv::Matx<double, 8, 8>::zeros();
    cv::Matx<double, 8, 1> b = cv::Matx<double, 8, 1>::zeros();
    int used = 0;
    for (size_t i = 0; i < q0.size(); ++i) {
      const double x = q0[i].x, y = q0[i].y;
      const double w = Hn(2, 0) * x + Hn(2, 1) * y + Hn(2, 2);
      if (std::abs(w) < 1e-12) continue;
      const double u = (Hn(0, 0) * x + Hn(0, 1) * y + Hn(0, 2)) / w;
      const double v = (Hn(1, 0) * x + Hn(1, 1) * y + Hn(1, 2)) / w;
      const double ru = u - q1[i].x, rv = v - q1[i].y;
      const double weight = Tukey(std::sqrt(ru * ru + rv * rv) / s1, scale);
      if (weight <= 0) continue;
      ++used;
      // d(u, v) / d(h00 h01 h02 h10 h11 h12 h20 h21), h22 fixed.
      const double ju[8] = {x / w, y / w, 1 / w, 0, 0, 0, -u * x / w, -u * y / w};
      const double jv[8] = {0, 0, 0, x / w, y / w, 1 / w, -v * x / w, -v * y / w};
      for (int r = 0; r < 8; ++r) {
        b(r) -= weight * (ju[r] * ru + jv[r] * rv);
        for (int k = 0; k < 8; ++k) A(r, k) += weight * (ju[r] * ju[k] + jv[r] * jv[k]);
      }
    }
    if (used < 8) return start;
    if (affine) {  // the perspective parameters stay 0
      for (int r = 6; r < 8; ++r) {
        for (int k = 0; k < 8; ++k) A(r, k) = A(k, r) = 0;
        A(r, r) = 1, b(r) = 0;
      }
    }
    cv::Matx<double, 8, 1> delta;
    if (!cv::solve(A, b, delta, cv::DECOMP_CHOLESKY)) return start;
    Homography next = Hn;
    for (int r = 0; r < 8; ++r) next(r / 3, r % 3) += delta(r);
    if (!IsFinite(next)) return start;
    double moved = 0;  // largest parameter step, normalised units
    for (int r = 0; r < 8; ++r) moved = std::max(moved, std::abs(delta(r)));
    Hn = next;
    if (moved < 1e-9) break;
  }
  const Homography H = Normalize(Invert(T1) * Hn * T0);
  return IsFinite(H) ? H : start;
}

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
  HomographyResult r = options.sampler == "prosac" ? EstimateByScore(points0, points1, options, scores)
                                                   : EstimateInOrder(points0, points1, options);
  if (!r.success || options.refit_scale <= 0) return r;
  const Homography refit =
      RefitHomography(r.H, points0, points1, options.refit_scale, 20, options.model == "affine");
  const double det = cv::determinant(refit);
  if (!IsFinite(refit) || std::abs(det) < 1e-8 || std::abs(det) > 1e8) return r;
  std::vector<bool> inliers(points0.size(), false);
  int count = 0;
  for (size_t i = 0; i < points0.size(); ++i) {
    const cv::Point2d d = Project(refit, cv::Point2d(points0[i])) - cv::Point2d(points1[i]);
    inliers[i] = std::sqrt(d.dot(d)) < options.threshold;
    count += inliers[i];
  }
  if (count < 4) return r;  // the refit drifted off the consensus: keep the consensus model
  r.H = refit;
  r.inliers = std::move(inliers);
  r.num_inliers = count;
  r.residual_px = InlierResidual(r.H, points0, points1, r.inliers);
  return r;
}

}  // namespace mapglue
