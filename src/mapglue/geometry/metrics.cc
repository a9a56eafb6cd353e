#include "mapglue/geometry/metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>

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

}  // namespace mapglue
