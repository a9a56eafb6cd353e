#include "mapglue/geometry/homography.h"

#include <cmath>
#include <limits>

namespace mapglue {

Homography Normalize(const Homography& h) {
  const double w = h(2, 2);
  if (std::abs(w) < 1e-12 || !std::isfinite(w)) return h;
  return h * (1.0 / w);
}

Homography Invert(const Homography& h) { return Normalize(h.inv(cv::DECOMP_LU)); }

Homography Translation(double tx, double ty) { return {1, 0, tx, 0, 1, ty, 0, 0, 1}; }

Homography ResizeTransform(double sx, double sy) {
  return {sx, 0, 0.5 * (sx - 1.0), 0, sy, 0.5 * (sy - 1.0), 0, 0, 1};
}

Homography ResizeTransform(const cv::Size& from, const cv::Size& to) {
  return ResizeTransform(static_cast<double>(to.width) / from.width, static_cast<double>(to.height) / from.height);
}

Homography Rescale(const Homography& h_1_from_0, const Homography& s0, const Homography& s1) {
  return Normalize(s1 * h_1_from_0 * Invert(s0));
}

Homography ShiftOrigin(const Homography& h, double origin_offset) {
  const Homography t = Translation(origin_offset, origin_offset);
  return Normalize(Invert(t) * h * t);
}

cv::Point2d Project(const Homography& h, const cv::Point2d& p) {
  const double x = h(0, 0) * p.x + h(0, 1) * p.y + h(0, 2);
  const double y = h(1, 0) * p.x + h(1, 1) * p.y + h(1, 2);
  const double w = h(2, 0) * p.x + h(2, 1) * p.y + h(2, 2);
  if (std::abs(w) < 1e-12) {
    const double inf = std::numeric_limits<double>::infinity();
    return {inf, inf};
  }
  return {x / w, y / w};
}

std::vector<cv::Point2d> Project(const Homography& h, const std::vector<cv::Point2d>& points) {
  std::vector<cv::Point2d> out;
  out.reserve(points.size());
  for (const auto& p : points) out.push_back(Project(h, p));
  return out;
}

std::vector<cv::Point2d> Corners(const cv::Size& size) {
  const double w = size.width - 1.0, h = size.height - 1.0;
  return {{0, 0}, {w, 0}, {w, h}, {0, h}};
}

bool IsFinite(const Homography& h) {
  for (int i = 0; i < 9; ++i)
    if (!std::isfinite(h.val[i])) return false;
  const double det = cv::determinant(h);
  return std::isfinite(det) && std::abs(det) > 1e-12;
}

}  // namespace mapglue
