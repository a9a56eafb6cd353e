#include "mapglue/register/register.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/json_util.h"
#include "mapglue/core/timer.h"
#include "mapglue/geometry/homography.h"

namespace mapglue {

void RegisterOptions::Check() const {
  MinimalGcps(transform);
  Require(coarse_side >= 64, "register: coarse_side must be >= 64, got ", coarse_side);
  Require(tile_size >= 64, "register: tile_size must be >= 64, got ", tile_size);
  Require(max_tiles >= 1, "register: max_tiles must be >= 1, got ", max_tiles);
  Require(std::isfinite(search_margin), "register: search_margin must be finite");
  Require(tile_margin >= 0, "register: tile_margin must be >= 0, got ", tile_margin);
  Require(max_tile_shift > 0, "register: max_tile_shift must be > 0, got ", max_tile_shift);
  Require(grid >= 1 && coarse_grid >= 2, "register: grid must be >= 1 and coarse_grid >= 2");
  Require(gcp_threshold >= 0, "register: gcp_threshold must be >= 0 (0: automatic), got ", gcp_threshold);
  Require(gdal_cache_mb >= 16, "register: gdal_cache_mb must be >= 16, got ", gdal_cache_mb);
}

namespace {

MatchOptions CoarseMatchOptions(MatchOptions m, const RegisterOptions& o) {
  m.max_side = o.coarse_side;
  return m;
}

MatchOptions FineMatchOptions(MatchOptions m, const RegisterOptions& o) {
  m.max_side = o.tile_size;
  m.rotations = 1;  // the REF window is warped into the tile's frame by the coarse model
  return m;
}

// sqrt |det J| of H at p: REF pixels per SRC pixel there.
double LocalScale(const Homography& h, const cv::Point2d& p) {
  const cv::Point2d dx = (Project(h, p + cv::Point2d(1, 0)) - Project(h, p - cv::Point2d(1, 0))) * 0.5;
  const cv::Point2d dy = (Project(h, p + cv::Point2d(0, 1)) - Project(h, p - cv::Point2d(0, 1))) * 0.5;
  return std::sqrt(std::abs(dx.x * dy.y - dx.y * dy.x));
}

// The pixel rectangle covering `points` (pixel centres), widened by `margin`.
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

// The rectangle's border sampled (corners and edge points), in order around it (a polygon): its
// footprint under a model.
std::vector<cv::Point2d> Outline(const cv::Rect2d& r, int per_side = 4) {
  std::vector<cv::Point2d> p;
  const cv::Point2d corners[4] = {{r.x, r.y}, {r.x + r.width, r.y}, {r.x + r.width, r.y + r.height}, {r.x, r.y + r.height}};
  for (int side = 0; side < 4; ++side)
    for (int i = 0; i < per_side; ++i)
      p.push_back(corners[side] + (corners[(side + 1) % 4] - corners[side]) * (static_cast<double>(i) / per_side));
  return p;
}

// Pixel-centre extent of an image of `size` (corners at -0.5 and size - 0.5).
cv::Rect2d Extent(const cv::Rect& r) { return {r.x - 0.5, r.y - 0.5, double(r.width), double(r.height)}; }

// The grid x grid lattice of cell centres over `r`.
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

// Splits [0, length) into n nearly equal parts.
std::vector<int> Cuts(int length, int n) {
  std::vector<int> c;
  for (int i = 0; i <= n; ++i) c.push_back(static_cast<int>(std::lround(static_cast<double>(i) * length / n)));
  return c;
}

// Longer side at most `side`, for LoadOptions::max_side (0: full resolution).
int MaxSideFor(const cv::Rect& window, double scale) {
  if (scale >= 1) return 0;
  return std::max(16, static_cast<int>(std::ceil(std::max(window.width, window.height) * scale)));
}

}  // namespace

Registrar::Registrar(const MatchOptions& match, const RegisterOptions& options)
    : options_((options.Check(), options)),
      coarse_(CoarseMatchOptions(match, options)),
      fine_(FineMatchOptions(match, options)) {
  LimitGdalCache(static_cast<int64_t>(options_.gdal_cache_mb) << 20);
}

const Image& Registrar::ReferenceImage(const std::string& ref, const cv::Rect& window, const cv::Size& size,
                                       int max_side) {
  const std::string key = ref + "|" + std::to_string(window.x) + "," + std::to_string(window.y) + "," +
                          std::to_string(window.width) + "," + std::to_string(window.height) + "|" +
                          std::to_string(max_side);
  auto it = reference_cache_.find(key);
  if (it != reference_cache_.end()) return it->second;
  if (reference_cache_.size() >= 4) reference_cache_.clear();
  LoadOptions load;
  load.max_side = max_side;
  load.max_pixels = 1e12;  // read decimated: the limit is on what would be decoded, not held
  if (window != cv::Rect(cv::Point(), size)) load.window = window;
  return reference_cache_.emplace(key, LoadImage(ref, load)).first->second;
}

RegisterResult Registrar::Register(const std::string& src, const std::string& ref, const RegisterProgress& progress) {
  Stopwatch total;
  RegisterResult r;
  r.options = options_;
  r.src = src;
  r.ref = ref;
  for (const std::string* p : {&src, &ref}) {
    Require(std::filesystem::exists(*p), *p, ": no such file");
    Require(!std::filesystem::is_directory(*p), *p, ": is a folder, not an image file");
  }
  r.src_size = RasterSize(src);
  r.ref_size = RasterSize(ref);
  r.src_georef = ReadGeoreference(src);
  r.ref_georef = ReadGeoreference(ref);
  const cv::Rect ref_rect(cv::Point(), r.ref_size);

  // Where to look in REF: SRC's footprint through both georeferencings, widened.
  r.search_window = ref_rect;
  double georef_scale = 0;  // REF px per SRC px from the two georeferencings (0: unknown)
  if (r.src_georef.valid() && r.ref_georef.valid()) {
    const auto footprint = PixelsThroughGeoreference(src, ref, Outline(Extent(cv::Rect(cv::Point(), r.src_size))));
    if (!footprint.empty()) {
      std::vector<cv::Point2f> polygon(footprint.begin(), footprint.end());
      georef_scale = std::sqrt(cv::contourArea(polygon) / (double(r.src_size.width) * r.src_size.height));
      const cv::Rect box = BoundingRect(footprint, 0);
      const double margin =
          options_.search_margin >= 0 ? options_.search_margin : std::max(256.0, 0.25 * std::max(box.width, box.height));
      const cv::Rect window = BoundingRect(footprint, margin) & ref_rect;
      if (window.area() > 0) {
        r.search_window = window;
        r.searched_by_georef = true;
      }
    }
    if (!r.searched_by_georef) r.failure = "SRC's own georeferencing does not overlap REF; searched all of REF";
  }

  // Coarse: both images reduced.
  if (progress) progress("coarse", 0, 1);
  Stopwatch coarse_time;
  // With both georeferencings, both are read at one ground resolution (the matcher then sees one
  // scale), the larger of SRC and REF's window at coarse_side; otherwise each at coarse_side.
  int src_side = options_.coarse_side, ref_side = options_.coarse_side;
  if (r.searched_by_georef && georef_scale > 0) {
    const double src_longer = std::max(r.src_size.width, r.src_size.height);
    const double window_longer = std::max(r.search_window.width, r.search_window.height);
    const double f = std::min(1.0, options_.coarse_side / std::max(src_longer, window_longer / georef_scale));
    src_side = std::max(64, static_cast<int>(std::ceil(src_longer * f)));
    ref_side = std::max(64, static_cast<int>(std::ceil(window_longer * f / georef_scale)));
  }
  LoadOptions load;
  load.max_side = std::min(src_side, options_.coarse_side);
  load.max_pixels = 1e12;
  const Image src_coarse = LoadImage(src, load);
  const Image& ref_coarse = ReferenceImage(ref, r.search_window, r.ref_size, std::min(ref_side, options_.coarse_side));
  r.coarse = coarse_.Match(src_coarse, ref_coarse);
  r.seconds.coarse = coarse_time.seconds();
  const Homography& H = r.coarse.H;
  if (!r.coarse.success || !IsFinite(H)) {
    r.failure = "coarse match: " + (r.coarse.failure.empty() ? std::string("no model") : r.coarse.failure);
    r.seconds.total = total.seconds();
    return r;
  }
  const cv::Point2d src_centre((r.src_size.width - 1) / 2.0, (r.src_size.height - 1) / 2.0);
  r.ref_px_per_src_px = LocalScale(H, src_centre);
  // REF pixels per pixel of the coarse match (the coarser of the two reduced images).
  const double src_coarse_scale = src_coarse.from_original(0, 0), ref_coarse_scale = ref_coarse.from_original(0, 0);
  const double coarse_ref_px = std::max(1.0 / ref_coarse_scale, r.ref_px_per_src_px / src_coarse_scale);

  const bool reduced = src_coarse.size() != r.src_size || ref_coarse.size() != r.search_window.size();
  if (options_.fine && reduced) FineStage(&r, progress);
  const bool tiles_gave_points = !r.points.empty();
  if (!tiles_gave_points) {
    for (const auto& p : Lattice(cv::Rect(cv::Point(), r.src_size), options_.coarse_grid)) {
      const cv::Point2d q = Project(H, p);
      if (Inside(q, r.ref_size)) r.points.push_back({p, q, -1, {}, false});
    }
  }

  // The global model.
  Stopwatch fit_time;
  const double matching_ref_px = tiles_gave_points ? std::max(1.0, r.ref_px_per_src_px) : coarse_ref_px;
  r.gcp_threshold = options_.gcp_threshold > 0 ? options_.gcp_threshold : 3 * matching_ref_px;
  GcpFitOptions fit;
  fit.transform = options_.transform;
  fit.threshold_px = r.gcp_threshold;
  std::vector<cv::Point2d> s, d;
  for (const auto& p : r.points) {
    s.push_back(p.src);
    d.push_back(p.ref);
  }
  r.fit = FitGcpModel(s, d, fit);
  for (size_t i = 0; i < r.points.size(); ++i) {
    r.points[i].residual = r.fit.model.Forward(r.points[i].src) - r.points[i].ref;
    r.points[i].inlier = i < r.fit.inliers.size() && r.fit.inliers[i];
  }
  r.seconds.fit = fit_time.seconds();
  r.success = r.fit.success;
  if (!r.success) r.failure = "global " + options_.transform + " fit: " + r.fit.failure;
  else r.failure.clear();
  r.seconds.total = total.seconds();
  return r;
}

void Registrar::FineStage(RegisterResult* r, const RegisterProgress& progress) {
  Stopwatch fine_time;
  r->fine_stage = true;
  const Homography& H = r->coarse.H;
  // Matching resolution: the coarser of the two images (matching pixels per SRC pixel).
  const double s = r->ref_px_per_src_px;
  const double f_src = std::min(1.0, s);
  const double ref_px_per_match_px = s / f_src;
  const double f_ref = 1.0 / ref_px_per_match_px;
  const int side = std::max(64, static_cast<int>(std::lround(options_.tile_size / f_src)));
  const int nx = (r->src_size.width + side - 1) / side, ny = (r->src_size.height + side - 1) / side;
  const std::vector<int> cx = Cuts(r->src_size.width, nx), cy = Cuts(r->src_size.height, ny);
  std::vector<cv::Rect> windows;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) windows.emplace_back(cx[i], cy[j], cx[i + 1] - cx[i], cy[j + 1] - cy[j]);
  if (static_cast<int>(windows.size()) > options_.max_tiles) {
    std::vector<cv::Rect> kept;
    const double step = static_cast<double>(windows.size()) / options_.max_tiles;
    for (int k = 0; k < options_.max_tiles; ++k) kept.push_back(windows[static_cast<size_t>(k * step)]);
    windows = kept;
  }
  const cv::Rect ref_rect(cv::Point(), r->ref_size);
  const int n = static_cast<int>(windows.size());
  for (int k = 0; k < n; ++k) {
    if (progress) progress("tiles", k, n);
    Stopwatch tile_time;
    RegisterTile t;
    t.src_window = windows[k];
    t.scale = f_src;
    const std::vector<cv::Point2d> footprint = Project(H, Outline(Extent(t.src_window)));
    const cv::Rect box = BoundingRect(footprint, options_.tile_margin * ref_px_per_match_px);
    const cv::Rect inside = box & ref_rect;
    const cv::Rect bare = BoundingRect(footprint, 0);
    if (bare.area() <= 0 || (bare & ref_rect).area() < 0.3 * bare.area()) {
      t.reason = "outside REF (under the coarse model)";
    } else {
      t.ref_window = inside;
      LoadOptions load_src;
      load_src.window = t.src_window;
      load_src.max_side = MaxSideFor(t.src_window, f_src);
      const Image src_tile = LoadImage(r->src, load_src);
      LoadOptions load_ref;
      load_ref.window = inside;
      load_ref.max_side = MaxSideFor(inside, f_ref);
      load_ref.max_pixels = 1e12;
      const Image ref_window = LoadImage(r->ref, load_ref);
      // REF resampled into the tile's frame: tile pixel -> SRC pixel -> REF pixel -> window pixel.
      const cv::Matx33d to_window = ref_window.from_original * H * Invert(src_tile.from_original);
      cv::Mat warped;
      cv::warpPerspective(ref_window.rgb, warped, cv::Mat(to_window), src_tile.size(),
                          cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT, cv::Scalar::all(0));
      Image ref_tile = ImageFromRgb(warped, r->ref);
      ref_tile.from_original = src_tile.from_original;  // in SRC pixels as the coarse model predicts them
      ref_tile.original_size = r->src_size;
      const MatchResult m = fine_.Match(src_tile, ref_tile);
      t.matches = static_cast<int>(m.points0.size());
      t.inliers = m.num_inliers;
      t.verification_score = m.verification_score;
      if (!m.success) {
        t.reason = "no match: " + m.failure;
      } else {
        // m.H corrects the coarse model in SRC pixels: REF = H * m.H * SRC.
        for (const auto& c : Outline(Extent(t.src_window), 1))
          t.shift_px = std::max(t.shift_px, cv::norm(Project(m.H, c) - c) * f_src);
        if (!std::isfinite(t.shift_px) || t.shift_px > options_.max_tile_shift) {
          t.reason = detail::Concat("correction of ", t.shift_px, " px exceeds max_tile_shift (",
                                    options_.max_tile_shift, ")");
        } else {
          const Homography local = Normalize(H * m.H);
          for (const auto& p : Lattice(t.src_window, options_.grid)) {
            const cv::Point2d q = Project(local, p);
            if (!Inside(q, r->ref_size)) continue;
            r->points.push_back({p, q, k, {}, false});
            ++t.num_points;
          }
          t.used = t.num_points > 0;
          if (!t.used) t.reason = "its control points fall outside REF";
        }
      }
    }
    t.seconds = tile_time.seconds();
    r->tiles.push_back(t);
  }
  if (progress) progress("tiles", n, n);
  r->seconds.fine = fine_time.seconds();
}

nlohmann::json RegisterReportJson(const RegisterResult& r) {
  const bool geo = r.ref_georef.valid();
  const auto& g = r.ref_georef.geotransform;
  // Map units per REF pixel (along the geotransform's axes, their mean).
  const double map_per_px = geo ? 0.5 * (std::hypot(g[1], g[4]) + std::hypot(g[2], g[5])) : 0;
  nlohmann::json points = nlohmann::json::array();
  double sum_px = 0, sum_map = 0;
  for (const auto& p : r.points) {
    nlohmann::json j = {{"src", {p.src.x, p.src.y}},
                        {"ref", {p.ref.x, p.ref.y}},
                        {"tile", p.tile},
                        {"residual_px", cv::norm(p.residual)},
                        {"inlier", p.inlier}};
    if (geo) {
      const cv::Point2d map = r.ref_georef.ToMap(p.ref);
      const double e = cv::norm(r.ref_georef.ToMap(p.ref + p.residual) - map);
      j["map"] = {map.x, map.y};
      j["residual_map"] = e;
      if (p.inlier) sum_map += e * e;
    }
    if (p.inlier) sum_px += cv::norm(p.residual) * cv::norm(p.residual);
    points.push_back(j);
  }
  const int inliers = r.fit.num_inliers;
  nlohmann::json tiles = nlohmann::json::array();
  int used = 0;
  for (const auto& t : r.tiles) {
    nlohmann::json j = {{"src_window", RectJson(t.src_window)},
                        {"ref_window", RectJson(t.ref_window)},
                        {"scale", t.scale},
                        {"used", t.used},
                        {"matches", t.matches},
                        {"inliers", t.inliers},
                        {"verification_score", t.verification_score},
                        {"shift_px", NumberOrNull(t.shift_px)},
                        {"points", t.num_points},
                        {"seconds", t.seconds}};
    if (!t.used) j["reason"] = t.reason;
    used += t.used;
    tiles.push_back(j);
  }
  nlohmann::json model = GcpModelJson(r.fit.model);
  nlohmann::json corners = nlohmann::json::array();
  if (r.success) {
    for (const auto& c : Outline(Extent(cv::Rect(cv::Point(), r.src_size)), 1)) {
      const cv::Point2d q = r.fit.model.Forward(c);
      nlohmann::json j = {{"src", {c.x, c.y}}, {"ref", {q.x, q.y}}};
      if (geo) {
        const cv::Point2d m = r.ref_georef.ToMap(q);
        j["map"] = {m.x, m.y};
      }
      corners.push_back(j);
    }
    if (geo && r.fit.model.order <= 1) {
      // Map coordinates from SRC pixels (pixel centres): the geotransform (centre-based) after H.
      const Homography gt(g[1], g[2], g[0] + 0.5 * (g[1] + g[2]), g[4], g[5], g[3] + 0.5 * (g[4] + g[5]), 0, 0, 1);
      model["H_map_from_src"] = HomographyJson(gt * r.fit.model.H);
    }
  }
  model["src_corners"] = corners;
  const RegisterOptions& o = r.options;
  nlohmann::json j = {
      {"src", r.src},
      {"ref", r.ref},
      {"success", r.success},
      {"src_size", {r.src_size.width, r.src_size.height}},
      {"ref_size", {r.ref_size.width, r.ref_size.height}},
      {"georeferenced", geo},
      {"units", geo ? "REF pixels and REF's map units" : "REF pixels (REF has no georeferencing)"},
      {"crs", r.ref_georef.wkt},
      {"ref_geotransform", r.ref_georef.geotransform},
      {"src_has_georeference", r.src_georef.valid()},
      {"search", {{"window", RectJson(r.search_window)}, {"from_src_georeference", r.searched_by_georef}}},
      {"coarse", ToJson(r.coarse)},
      {"ref_px_per_src_px", r.ref_px_per_src_px},
      {"fine", {{"ran", r.fine_stage}, {"tiles_used", used}, {"tiles_rejected", r.tiles.size() - used}, {"tiles", tiles}}},
      {"model", model},
      {"control_points", points},
      {"num_points", r.points.size()},
      {"num_inliers", inliers},
      {"gcp_threshold_px", r.gcp_threshold},
      {"rms_px", inliers ? std::sqrt(sum_px / inliers) : 0.0},
      {"seconds",
       {{"coarse", r.seconds.coarse}, {"fine", r.seconds.fine}, {"fit", r.seconds.fit}, {"total", r.seconds.total}}},
      {"options",
       {{"transform", o.transform},
        {"coarse_side", o.coarse_side},
        {"search_margin", o.search_margin},
        {"fine", o.fine},
        {"tile_size", o.tile_size},
        {"max_tiles", o.max_tiles},
        {"tile_margin", o.tile_margin},
        {"max_tile_shift", o.max_tile_shift},
        {"grid", o.grid},
        {"coarse_grid", o.coarse_grid},
        {"gcp_threshold", o.gcp_threshold},
        {"gdal_cache_mb", o.gdal_cache_mb}}}};
  if (geo) {
    j["map_units_per_ref_px"] = map_per_px;
    j["rms_map"] = inliers ? std::sqrt(sum_map / inliers) : 0.0;
  }
  if (!r.success) j["failure"] = r.failure;
  return j;
}

}  // namespace mapglue
