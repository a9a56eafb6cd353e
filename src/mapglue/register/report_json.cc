// report.json of a registration (RegisterReportJson).
#include <cmath>

#include "mapglue/core/json_util.h"
#include "mapglue/geometry/homography.h"
#include "mapglue/register/register_internal.h"

namespace mapglue {

using namespace register_internal;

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
                        {"ref_matched", RectJson(t.ref_matched)},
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
  nlohmann::json attempts = nlohmann::json::array();
  for (const auto& a : r.coarse_attempts) {
    nlohmann::json j = {{"kind", a.kind},
                        {"scale", a.scale},
                        {"ref_px_per_px", a.ref_px_per_px},
                        {"src_window", RectJson(a.src_window)},
                        {"windows", a.windows},
                        {"verified", a.verified},
                        {"log10_nfa", a.log10_nfa},
                        {"ref_window", RectJson(a.ref_window)},
                        {"seconds", a.seconds}};
    if (!a.note.empty()) j["note"] = a.note;
    attempts.push_back(j);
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
      {"search",
       {{"window", RectJson(r.search_window)},
        {"from_src_georeference", r.searched_by_georef},
        {"georef_ref_px_per_src_px", r.georef_ref_px_per_src_px}}},
      {"coarse", ToJson(r.coarse)},
      {"coarse_attempts", attempts},
      {"ref_features",
       {{"extracted", r.ref_features.computed},
        {"reused", r.ref_features.memory_hits},
        {"read_from_cache", r.ref_features.disk_hits},
        {"cache_entries_rejected", r.ref_features.rejected}}},
      {"warnings", r.warnings},
      {"ref_px_per_src_px", r.ref_px_per_src_px},
      {"fine",
       {{"ran", r.fine_stage}, {"tiles_used", used}, {"tiles_rejected", r.tiles.size() - used}, {"tiles", tiles}}},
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
        {"coarse_levels", o.coarse_levels},
        {"coarse_windows", o.coarse_windows},
        {"scales", o.scales},
        {"search_margin", o.search_margin},
        {"fine", o.fine},
        {"tile_size", o.tile_size},
        {"max_tiles", o.max_tiles},
        {"min_tile_cover", o.min_tile_cover},
        {"tile_margin", o.tile_margin},
        {"max_tile_shift", o.max_tile_shift},
        {"grid", o.grid},
        {"coarse_grid", o.coarse_grid},
        {"gcp_threshold", o.gcp_threshold},
        {"gdal_cache_mb", o.gdal_cache_mb},
        {"cache_dir", o.cache_dir},
        {"cache_memory_mb", o.cache_memory_mb}}}};
  if (geo) {
    j["map_units_per_ref_px"] = map_per_px;
    j["rms_map"] = inliers ? std::sqrt(sum_map / inliers) : 0.0;
  }
  if (!r.success) j["failure"] = r.failure;
  return j;
}

}  // namespace mapglue
