// Pixel geometry shared by the coarse search, the fine tiles and the report.
#include <algorithm>
#include <cmath>

#include "mapglue/register/register_internal.h"

namespace mapglue {
namespace register_internal {

double LocalScale(const Homography& h, const cv::Point2d& p) {
  const cv::Point2d dx = (Project(h, p + cv::Point2d(1, 0)) - Project(h, p - cv::Point2d(1, 0))) * 0.5;
  const cv::Point2d dy = (Project(h, p + cv::Point2d(0, 1)) - Project(h, p - cv::Point2d(0, 1))) * 0.5;
  return std::sqrt(std::abs(dx.x * dy.y - dx.y * dy.x));
}

cv::Rect BoundingRect(const std::vector<cv::Point2d>& points, double margin) {
  double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
  for (const auto& p : points) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y)) return {};
    x0 = std::min(x0, p.x);
    y0 = std::min(y0, p.y);
    x1 = std::max(x1, p.x);
    y1 = std::max(y1, p.y);
  }
  const double lim = 1e9;
  x0 = std::max(-lim, std::floor(x0 - margin));
  y0 = std::max(-lim, std::floor(y0 - margin));
  x1 = std::min(lim, std::ceil(x1 + margin));
  y1 = std::min(lim, std::ceil(y1 + margin));
  return {static_cast<int>(x0), static_cast<int>(y0), static_cast<int>(x1 - x0) + 1, static_cast<int>(y1 - y0) + 1};
}

std::vector<cv::Point2d> Outline(const cv::Rect2d& r, int per_side) {
  std::vector<cv::Point2d> p;
  const cv::Point2d corners[4] = {{r.x, r.y}, {r.x + r.width, r.y}, {r.x + r.width, r.y + r.height}, {r.x, r.y + r.height}};
  for (int side = 0; side < 4; ++side)
    for (int i = 0; i < per_side; ++i)
      p.push_back(corners[side] + (corners[(side + 1) % 4] - corners[side]) * (static_cast<double>(i) / per_side));
  return p;
}

cv::Rect2d Extent(const cv::Rect& r) { return {r.x - 0.5, r.y - 0.5, double(r.width), double(r.height)}; }

std::vector<cv::Point2d> Lattice(const cv::Rect& r, int grid) {
  std::vector<cv::Point2d> p;
  for (int j = 0; j < grid; ++j)
    for (int i = 0; i < grid; ++i)
      p.emplace_back(r.x - 0.5 + (i + 0.5) * r.width / grid, r.y - 0.5 + (j + 0.5) * r.height / grid);
  return p;
}

bool Inside(const cv::Point2d& p, const cv::Size& size) {
  return p.x >= -0.5 && p.y >= -0.5 && p.x <= size.width - 0.5 && p.y <= size.height - 0.5;
}

int MaxSideFor(const cv::Rect& window, double scale) {
  if (scale >= 1) return 0;
  return std::max(16, static_cast<int>(std::ceil(std::max(window.width, window.height) * scale)));
}

double NearestPowerOfTwo(double x) {
  return std::pow(2.0, std::round(std::log2(x)));
}

std::vector<int> GridOrigins(int length, int g) {
  std::vector<int> o = {0};
  while (o.back() + 2 * g < length) o.push_back(o.back() + g);
  return o;
}

}  // namespace register_internal
}  // namespace mapglue
