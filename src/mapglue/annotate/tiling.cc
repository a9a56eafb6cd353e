#include "mapglue/annotate/tiling.h"

#include <algorithm>
#include <cmath>

#include "mapglue/core/error.h"

namespace mapglue {

void TileOptions::Check() const {
  Require(tile_size >= 64 && tile_size <= 8192, "tile size must be 64..8192 px, got ", tile_size);
  Require(stride >= 1, "tile stride must be >= 1 px, got ", stride);
  Require(margin >= 0, "tile margin must be >= 0 px, got ", margin);
  Require(empty_level >= 0 && empty_level <= 255, "empty level must be 0..255, got ", empty_level);
  Require(max_empty_fraction >= 0 && max_empty_fraction <= 1, "max empty fraction must be in [0, 1], got ",
          max_empty_fraction);
}

Homography TileHomography(const Homography& H_ref_from_src, const cv::Point& src_origin, const cv::Point& ref_origin) {
  return Normalize(Translation(-ref_origin.x, -ref_origin.y) * H_ref_from_src *
                   Translation(src_origin.x, src_origin.y));
}

std::vector<TilePlan> PlanTiles(const cv::Size& src_size, const cv::Size& ref_size, const Homography& H_ref_from_src,
                                const TileOptions& options) {
  options.Check();
  Require(IsFinite(H_ref_from_src), "tiling: the homography is not finite or not invertible");
  const int t = options.tile_size;
  auto count = [&](int extent) {
    const int usable = extent - 2 * options.margin - t;
    return usable < 0 ? 0 : usable / options.stride + 1;
  };
  const int cols = count(src_size.width), rows = count(src_size.height);
  const cv::Rect ref_bounds(cv::Point(), ref_size);
  std::vector<TilePlan> plans;
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      TilePlan p;
      p.index = r * cols + c;
      p.row = r;
      p.col = c;
      p.src_rect = {options.margin + c * options.stride, options.margin + r * options.stride, t, t};
      const double half = (t - 1) / 2.0;
      const cv::Point2d centre = Project(H_ref_from_src, {p.src_rect.x + half, p.src_rect.y + half});
      if (!std::isfinite(centre.x) || !std::isfinite(centre.y)) {
        p.inside = false;
        plans.push_back(p);
        continue;
      }
      const double x0 = std::round(centre.x - half), y0 = std::round(centre.y - half);
      const bool representable = std::abs(x0) < 1e9 && std::abs(y0) < 1e9;
      p.ref_rect = representable ? cv::Rect(static_cast<int>(x0), static_cast<int>(y0), t, t) : cv::Rect();
      p.inside = representable && (p.ref_rect & ref_bounds) == p.ref_rect;
      p.H_tile = TileHomography(H_ref_from_src, p.src_rect.tl(), p.ref_rect.tl());
      plans.push_back(p);
    }
  }
  return plans;
}

double EmptyFraction(const cv::Mat& rgb, int empty_level) {
  if (rgb.empty()) return 1.0;
  cv::Mat mask;
  const cv::Scalar hi = cv::Scalar::all(empty_level);
  cv::inRange(rgb, cv::Scalar::all(0), hi, mask);
  return static_cast<double>(cv::countNonZero(mask)) / static_cast<double>(rgb.total());
}

}  // namespace mapglue
