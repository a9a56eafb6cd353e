#include "mapglue/geometry/metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "mapglue/core/error.h"

namespace mapglue {

double MeanCornerError(const Homography& estimate, const Homography& truth, const cv::Size& size) {
  const double inf = std::numeric_limits<double>::infinity();
  if (!IsFinite(estimate)) return inf;
  double sum = 0;
  for (const auto& corner : Corners(size)) {
    const cv::Point2d a = Project(estimate, corner), b = Project(truth, corner);
    const double d = std::hypot(a.x - b.x, a.y - b.y);
    if (!std::isfinite(d)) return inf;
    sum += d;
  }
  return sum / 4.0;
}

std::vector<double> PoseAuc(std::vector<double> errors, const std::vector<double>& thresholds) {
  std::vector<double> aucs(thresholds.size(), 0.0);
  if (errors.empty()) return aucs;
  std::sort(errors.begin(), errors.end());
  const double n = static_cast<double>(errors.size());
  // Recall curve through (0, 0) and (e_i, i / n), integrated by trapezoids over the errors below
  // the threshold, then held flat up to the threshold (the convention of the reference protocol).
  for (size_t t = 0; t < thresholds.size(); ++t) {
    const double limit = thresholds[t];
    double area = 0, prev_e = 0, prev_r = 0;
    for (size_t i = 0; i < errors.size() && errors[i] < limit; ++i) {
      const double r = (i + 1) / n;
      area += 0.5 * (prev_r + r) * (errors[i] - prev_e);
      prev_e = errors[i], prev_r = r;
    }
    area += prev_r * (limit - prev_e);
    aucs[t] = area / limit;
  }
  return aucs;
}

std::vector<double> ReprojectionErrors(const Homography& H_1_from_0, const std::vector<cv::Point2f>& points0,
                                       const std::vector<cv::Point2f>& points1) {
  std::vector<double> errors(points0.size());
  for (size_t i = 0; i < points0.size(); ++i) {
    const cv::Point2d p = Project(H_1_from_0, cv::Point2d(points0[i]));
    errors[i] = std::hypot(p.x - points1[i].x, p.y - points1[i].y);
  }
  return errors;
}

int CountBelow(const std::vector<double>& errors, double threshold) {
  return static_cast<int>(std::count_if(errors.begin(), errors.end(), [&](double e) { return e < threshold; }));
}

double Log10MatchNfa(int n, int k, double threshold, const cv::Size& size, double tests) {
  Require(n >= 0 && k >= 0 && k <= n, "match NFA: need 0 <= k <= n, got k = ", k, ", n = ", n);
  Require(threshold > 0 && size.area() > 0 && tests >= 1, "match NFA: threshold, image size and tests must be positive");
  if (k == 0) return std::log10(tests);
  const double p = std::min(1.0, CV_PI * threshold * threshold / size.area());
  if (p >= 1) return std::log10(tests);
  // The binomial tail in logs, each term scaled by the largest.
  const auto log_term = [&](int i) {
    return std::lgamma(n + 1.0) - std::lgamma(i + 1.0) - std::lgamma(n - i + 1.0) + i * std::log(p) +
           (n - i) * std::log1p(-p);
  };
  double top = log_term(k);
  for (int i = k + 1; i <= n; ++i) top = std::max(top, log_term(i));
  double sum = 0;
  for (int i = k; i <= n; ++i) sum += std::exp(log_term(i) - top);
  return std::log10(tests) + (top + std::log(sum)) / std::log(10.0);
}

}  // namespace mapglue
