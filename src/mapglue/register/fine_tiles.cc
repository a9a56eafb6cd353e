// The fine stage: cells of a fixed grid over REF matched at the matching resolution against SRC
// warped into them by the coarse model; each accepted tile gives a lattice of control points.
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/timer.h"
#include "mapglue/geometry/homography.h"
#include "mapglue/register/register_internal.h"

namespace mapglue {

using namespace register_internal;

namespace {

// A large rectangle inside both `cell` and the convex `footprint` (about the largest when the
// footprint's edges are near the axes): the cell shrunk about the centroid of their intersection
// until its corners are inside the footprint, then each side pushed out as far as it stays inside.
cv::Rect InnerRect(const std::vector<cv::Point2d>& footprint, const cv::Rect& cell) {
  std::vector<cv::Point2f> points(footprint.begin(), footprint.end()), hull, box, clip;
  if (points.size() < 3 || cell.area() <= 0) return {};
  cv::convexHull(points, hull);
  for (const auto& q : Outline(Extent(cell), 1)) box.emplace_back(q);
  if (cv::intersectConvexConvex(hull, box, clip) <= 0 || clip.size() < 3) return {};
  const cv::Moments m = cv::moments(clip);
  if (m.m00 <= 0) return {};
  const cv::Point2d c(m.m10 / m.m00, m.m01 / m.m00);
  auto inside = [&](const cv::Rect& r) {
    if (r.width <= 0 || r.height <= 0 || (r & cell) != r) return false;
    for (const auto& q : Outline(Extent(r), 1))
      if (cv::pointPolygonTest(hull, cv::Point2f(q), false) < 0) return false;
    return true;
  };
  // The pixels whose extent lies in the cell's extent scaled by t about c.
  auto shrunk = [&](double t) {
    const cv::Rect2d e = Extent(cell);
    const double x0 = c.x + (e.x - c.x) * t, x1 = c.x + (e.x + e.width - c.x) * t;
    const double y0 = c.y + (e.y - c.y) * t, y1 = c.y + (e.y + e.height - c.y) * t;
    return cv::Rect(cv::Point(static_cast<int>(std::ceil(x0 + 0.5)), static_cast<int>(std::ceil(y0 + 0.5))),
                    cv::Point(static_cast<int>(std::floor(x1 + 0.5)), static_cast<int>(std::floor(y1 + 0.5))));
  };
  cv::Rect r = shrunk(1);
  if (inside(r)) return r;
  double lo = 0, hi = 1;
  for (int i = 0; i < 12; ++i) (inside(shrunk((lo + hi) / 2)) ? lo : hi) = (lo + hi) / 2;
  r = shrunk(lo);
  if (!inside(r)) return {};
  // Side k (left, right, top, bottom) moved out by n px.
  auto grown = [](cv::Rect q, int k, int n) {
    if (k == 0) q.x -= n;
    if (k == 2) q.y -= n;
    (k < 2 ? q.width : q.height) += n;
    return q;
  };
  for (int round = 0; round < 2; ++round)
    for (int k = 0; k < 4; ++k) {
      const int room[4] = {r.x - cell.x, cell.br().x - r.br().x, r.y - cell.y, cell.br().y - r.br().y};
      int a = 0, b = room[k];
      while (a < b) {
        const int mid = (a + b + 1) / 2;
        const bool fits = inside(grown(r, k, mid));
        a = fits ? mid : a;
        b = fits ? b : mid - 1;
      }
      r = grown(r, k, a);
    }
  return r;
}

// At most n of `centres`, spread out: the one farthest from their centroid, then repeatedly the
// one farthest from those chosen. Returns indices in increasing order.
std::vector<size_t> SpreadOut(const std::vector<cv::Point2d>& centres, int n) {
  std::vector<size_t> chosen;
  if (centres.empty()) return chosen;
  if (static_cast<int>(centres.size()) <= n) {
    for (size_t i = 0; i < centres.size(); ++i) chosen.push_back(i);
    return chosen;
  }
  cv::Point2d mean(0, 0);
  for (const auto& c : centres) mean += c;
  mean *= 1.0 / centres.size();
  std::vector<double> dist(centres.size());
  for (size_t i = 0; i < centres.size(); ++i) dist[i] = cv::norm(centres[i] - mean);
  while (static_cast<int>(chosen.size()) < n) {
    const size_t next = std::max_element(dist.begin(), dist.end()) - dist.begin();
    chosen.push_back(next);
    for (size_t i = 0; i < centres.size(); ++i) dist[i] = std::min(dist[i], cv::norm(centres[i] - centres[next]));
  }
  std::sort(chosen.begin(), chosen.end());
  return chosen;
}

}  // namespace

void Registrar::FineStage(RegisterResult* r, const RegisterProgress& progress) {
  Stopwatch fine_time;
  r->fine_stage = true;
  const Homography& H = r->coarse.H;
  const Homography H_inv = Invert(H);
  // Matching resolution: the coarser of the two images, as REF px per matching px snapped to a
  // power of two (so that the cells, and REF's features of them, are the same for every source).
  const double s = r->ref_px_per_src_px;
  const double d = std::max(1.0, NearestPowerOfTwo(std::max(1.0, s)));
  const double f_src = s / d;  // matching px per SRC px
  // Cells of tile_size matching px every half cell (GridOrigins), fixed over REF: their REF
  // features are the same for every source. Each cell is matched on its part that SRC covers
  // whole (InnerRect: the warped SRC then has no empty pixels, whose edge would pull the match and
  // the refinement), against the cell's REF features inside that part; the tiles are the cells
  // whose part is at least min_tile_cover of them (edge cells too: without them a SRC a little
  // larger than a cell would give few tiles, and the global fit would extrapolate). When none
  // is, SRC is small: the cell whose central part holds its centre, with REF's features of the
  // part alone (both images of the tile then hold as many keypoints).
  const int g = std::max(32, static_cast<int>(std::lround(options_.tile_size * d / 2)));
  const cv::Rect ref_rect(cv::Point(), r->ref_size), src_rect(cv::Point(), r->src_size);
  const std::vector<cv::Point2d> footprint = Project(H, Outline(Extent(src_rect), 8));
  const cv::Point2d centre = Project(H, cv::Point2d((r->src_size.width - 1) / 2.0, (r->src_size.height - 1) / 2.0));
  const std::vector<int> ox = GridOrigins(r->ref_size.width, g), oy = GridOrigins(r->ref_size.height, g);
  const cv::Rect box = BoundingRect(footprint, 0);
  struct Cell {
    cv::Rect cell, part;  // REF pixels: the grid cell, and the part of it matched
  };
  std::vector<Cell> cells;
  std::vector<cv::Point2d> centres;
  Cell central;
  for (size_t j = 0; j < oy.size(); ++j)
    for (size_t i = 0; i < ox.size(); ++i) {
      const cv::Rect c = cv::Rect(ox[i], oy[j], 2 * g, 2 * g) & ref_rect;
      const double lo_x = i == 0 ? -1e300 : ox[i] + g / 2.0, hi_x = i + 1 == ox.size() ? 1e300 : ox[i] + 1.5 * g;
      const double lo_y = j == 0 ? -1e300 : oy[j] + g / 2.0, hi_y = j + 1 == oy.size() ? 1e300 : oy[j] + 1.5 * g;
      const bool holds_centre = centre.x >= lo_x && centre.x < hi_x && centre.y >= lo_y && centre.y < hi_y;
      if (!holds_centre && (c & box).area() < options_.min_tile_cover * c.area()) continue;
      const Cell cell{c, InnerRect(footprint, c)};
      if (holds_centre) central = cell;
      if (cell.part.area() < options_.min_tile_cover * c.area()) continue;
      cells.push_back(cell);
      centres.emplace_back(cell.part.x + cell.part.width / 2.0, cell.part.y + cell.part.height / 2.0);
    }
  const bool shared_cells = !cells.empty();
  if (!shared_cells && central.cell.area() > 0) {
    cells.push_back(central);
    centres.push_back(centre);
  }
  std::vector<Cell> kept;
  for (size_t i : SpreadOut(centres, options_.max_tiles)) kept.push_back(cells[i]);
  const int n = static_cast<int>(kept.size());
  for (int k = 0; k < n; ++k) {
    if (progress) progress("tiles", k, n);
    Stopwatch tile_time;
    RegisterTile t;
    t.ref_window = kept[k].cell;
    t.ref_matched = kept[k].part;
    t.scale = f_src;
    const cv::Rect& inner = t.ref_matched;
    if (inner.width < 32 * d || inner.height < 32 * d) {
      t.reason = "SRC covers too little of it";
      t.seconds = tile_time.seconds();
      r->tiles.push_back(t);
      continue;
    }
    const auto cell_image = ReferenceImage(r->ref, t.ref_window, r->ref_size, MaxSideFor(t.ref_window, 1.0 / d));
    const cv::Point2d a = Project(cell_image->from_original, cv::Point2d(inner.x, inner.y));
    const cv::Point2d b = Project(cell_image->from_original, cv::Point2d(inner.br()) - cv::Point2d(1, 1));
    const cv::Rect crop =
        cv::Rect(cv::Point(static_cast<int>(std::ceil(a.x)), static_cast<int>(std::ceil(a.y))),
                 cv::Point(static_cast<int>(std::floor(b.x)) + 1, static_cast<int>(std::floor(b.y)) + 1)) &
        cv::Rect(cv::Point(), cell_image->size());
    Image ref_tile = ImageFromRgb(cell_image->rgb(crop).clone(), r->ref);
    ref_tile.from_original = Homography(1, 0, -crop.x, 0, 1, -crop.y, 0, 0, 1) * cell_image->from_original;
    ref_tile.original_size = r->ref_size;
    // The cell's features inside the part, or (SRC smaller than a cell) those of the part.
    const ImageMatcher::MemberFeatureSource ref_features =
        shared_cells ? ReferenceFeatures(fine_, *cell_image, r, t.ref_window, crop)
                     : ReferenceFeatures(fine_, ref_tile, r, inner);
    // SRC around what the coarse model puts there.
    t.src_window = BoundingRect(Project(H_inv, Outline(Extent(inner))), options_.tile_margin / f_src + 2) & src_rect;
    LoadOptions load;
    load.window = t.src_window;
    load.max_side = MaxSideFor(t.src_window, f_src);
    const Image src_window = LoadImage(r->src, load);
    // SRC resampled into the tile's frame: window pixel -> SRC pixel -> REF pixel -> tile pixel.
    const Homography to_tile = ref_tile.from_original * H * Invert(src_window.from_original);
    cv::Mat warped;
    cv::warpPerspective(src_window.rgb, warped, cv::Mat(to_tile), ref_tile.size(), cv::INTER_LINEAR,
                        cv::BORDER_REPLICATE);
    Image src_tile = ImageFromRgb(warped, r->src);
    src_tile.from_original = ref_tile.from_original * H;  // SRC pixels where the coarse model puts them
    src_tile.original_size = r->src_size;
    const MatchResult m = fine_.Match(src_tile, ref_tile, ref_features);
    t.matches = static_cast<int>(m.points0.size());
    t.inliers = m.num_inliers;
    t.verification_score = m.verification_score;
    if (!m.success) {
      t.reason = "no match: " + m.failure;
    } else {
      // m.H maps SRC pixels to REF pixels; its change against the coarse model over the part.
      for (const auto& q : Outline(Extent(inner), 1)) {
        const cv::Point2d p = Project(H_inv, q);
        t.shift_px = std::max(t.shift_px, cv::norm(Project(m.H, p) - q) / d);
      }
      if (!std::isfinite(t.shift_px) || t.shift_px > options_.max_tile_shift) {
        t.reason =
            detail::Concat("correction of ", t.shift_px, " px exceeds max_tile_shift (", options_.max_tile_shift, ")");
      } else {
        const Homography local = Normalize(m.H);
        // The lattice over the part of the cell matched.
        for (const auto& q : Lattice(inner, options_.grid)) {
          const cv::Point2d p = Project(H_inv, q);
          const cv::Point2d refined = Project(local, p);
          if (!Inside(p, r->src_size) || !Inside(refined, r->ref_size)) continue;
          r->points.push_back({p, refined, k, {}, false});
          ++t.num_points;
        }
        t.used = t.num_points > 0;
        if (!t.used) t.reason = "its control points fall outside SRC or REF";
      }
    }
    t.seconds = tile_time.seconds();
    r->tiles.push_back(t);
  }
  if (progress) progress("tiles", n, n);
  r->seconds.fine = fine_time.seconds();
}

}  // namespace mapglue
