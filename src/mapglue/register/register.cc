#include "mapglue/register/register.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/json_util.h"
#include "mapglue/core/timer.h"
#include "mapglue/geometry/homography.h"
#include "mapglue/register/register_internal.h"

namespace mapglue {

using namespace register_internal;

void RegisterOptions::Check() const {
  MinimalGcps(transform);
  Require(coarse_side >= 64, "register: coarse_side must be >= 64, got ", coarse_side);
  Require(tile_size >= 64, "register: tile_size must be >= 64, got ", tile_size);
  Require(max_tiles >= 1, "register: max_tiles must be >= 1, got ", max_tiles);
  Require(min_tile_cover > 0 && min_tile_cover <= 1, "register: min_tile_cover must be in (0, 1], got ",
          min_tile_cover);
  Require(std::isfinite(search_margin), "register: search_margin must be finite");
  Require(georef_scale_tolerance == 0 || georef_scale_tolerance > 1,
          "register: georef_scale_tolerance must be > 1 (0: no check), got ", georef_scale_tolerance);
  Require(tile_margin >= 0, "register: tile_margin must be >= 0, got ", tile_margin);
  Require(max_tile_shift > 0, "register: max_tile_shift must be > 0, got ", max_tile_shift);
  Require(grid >= 1 && coarse_grid >= 2, "register: grid must be >= 1 and coarse_grid >= 2");
  Require(gcp_threshold >= 0, "register: gcp_threshold must be >= 0 (0: automatic), got ", gcp_threshold);
  Require(gdal_cache_mb >= 16, "register: gdal_cache_mb must be >= 16, got ", gdal_cache_mb);
  Require(coarse_levels >= 0, "register: coarse_levels must be >= 0, got ", coarse_levels);
  Require(coarse_windows >= 1, "register: coarse_windows must be >= 1, got ", coarse_windows);
  for (const double s : scales)
    Require(std::isfinite(s) && s >= 1.0 / 64 && s <= 64, "register: a scale must be in [1/64, 64], got ", s);
  Require(cache_memory_mb >= 0, "register: cache_memory_mb must be >= 0, got ", cache_memory_mb);
}

namespace {

// The ensemble runs SIFT first on REF's windows and tiles: where it is strong (a panchromatic or
// optical source) the learned member is never run. Learned first was 2.5x slower there
// (bench/bench_register.sh 4000 1200, pan: 14.3 s against 5.8 s, one thread) and saved 6 % on a
// map source (21.4 s against 22.6 s).
MatchOptions CoarseMatchOptions(MatchOptions m, const RegisterOptions& o) {
  m.max_side = o.coarse_side;
  m.classical_first = true;
  return m;
}

MatchOptions FineMatchOptions(MatchOptions m, const RegisterOptions& o) {
  m.max_side = o.tile_size;
  m.classical_first = true;
  m.rotations = 1;  // the REF window is warped into the tile's frame by the coarse model
  return m;
}

// The features whose keypoints lie in `crop` (pixels of the image they were extracted from), in
// the crop's pixels.
Features KeepInside(const Features& f, const cv::Rect& crop) {
  Features g;
  std::vector<int> rows;
  for (size_t i = 0; i < f.keypoints.size(); ++i) {
    const cv::Point2f& p = f.keypoints[i];
    if (p.x < crop.x - 0.5f || p.y < crop.y - 0.5f || p.x >= crop.x + crop.width - 0.5f ||
        p.y >= crop.y + crop.height - 0.5f)
      continue;
    rows.push_back(static_cast<int>(i));
    g.keypoints.emplace_back(p.x - crop.x, p.y - crop.y);
    g.scores.push_back(f.scores[i]);
  }
  auto pick = [&](const cv::Mat& m) {
    cv::Mat o;
    if (m.empty()) return o;
    o.create(static_cast<int>(rows.size()), m.cols, m.type());
    for (size_t k = 0; k < rows.size(); ++k) m.row(rows[k]).copyTo(o.row(static_cast<int>(k)));
    return o;
  };
  g.descriptors = pick(f.descriptors);
  g.semantic = pick(f.semantic);
  g.image_size = crop.size();
  return g;
}

}  // namespace

Registrar::Registrar(const MatchOptions& match, const RegisterOptions& options)
    : options_((options.Check(), options)),
      coarse_(CoarseMatchOptions(match, options)),
      fine_(FineMatchOptions(match, options)),
      cache_(options.cache_dir, static_cast<int64_t>(options.cache_memory_mb) << 20) {
  LimitGdalCache(static_cast<int64_t>(options_.gdal_cache_mb) << 20);
  for (const auto& f : coarse_.model_files()) model_identity_ += "model{" + FileIdentity(f) + "};";
}

std::shared_ptr<const Image> Registrar::ReferenceImage(const std::string& ref, const cv::Rect& window,
                                                       const cv::Size& size, int max_side) {
  const std::string key = ref + "|" + RectJson(window).dump() + "|" + std::to_string(max_side);
  auto it = reference_cache_.find(key);
  if (it != reference_cache_.end()) return it->second;
  if (reference_cache_.size() >= 4) reference_cache_.clear();
  LoadOptions load;
  load.max_side = max_side;
  load.max_pixels = 1e12;  // read decimated: the limit is on what would be decoded, not held
  if (window != cv::Rect(cv::Point(), size)) load.window = window;
  auto image = std::make_shared<const Image>(LoadImage(ref, load));
  reference_cache_.emplace(key, image);
  return image;
}

ImageMatcher::MemberFeatureSource Registrar::ReferenceFeatures(ImageMatcher& matcher, const Image& image,
                                                               RegisterResult* r, const cv::Rect& window,
                                                               const cv::Rect& crop) {
  return [this, &matcher, &image, r, window, crop](size_t member) {
    // Everything that decides REF's features of this window: the file, the window and the
    // resolution it was read at, the member's method and the matcher's settings, the model files.
    const std::string key = "ref{" + FileIdentity(r->ref) + "};window=" + RectJson(window).dump() +
                            ";read=" + std::to_string(image.width()) + "x" + std::to_string(image.height()) + ";" +
                            matcher.FeatureSignature(member) + ";" + model_identity_;
    const FeatureCacheStats before = cache_.stats();
    const FeatureCache::Entry features = cache_.Get(
        key, [&] { return std::vector<Features>{matcher.MemberFeatures(image, member)}; }, &r->warnings);
    const FeatureCacheStats& after = cache_.stats();
    r->ref_features.computed += after.computed - before.computed;
    r->ref_features.memory_hits += after.memory_hits - before.memory_hits;
    r->ref_features.disk_hits += after.disk_hits - before.disk_hits;
    r->ref_features.rejected += after.rejected - before.rejected;
    Require(features->size() == 1, key, ": a cache entry of ", features->size(), " feature sets");
    return crop.area() > 0 ? KeepInside(features->front(), crop) : features->front();
  };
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
  double margin = 0;  // REF px
  if (r.src_georef.valid() && r.ref_georef.valid()) {
    const auto footprint = PixelsThroughGeoreference(src, ref, Outline(Extent(cv::Rect(cv::Point(), r.src_size))));
    if (!footprint.empty()) {
      std::vector<cv::Point2f> polygon(footprint.begin(), footprint.end());
      const double georef_scale =
          std::sqrt(cv::contourArea(polygon) / (double(r.src_size.width) * r.src_size.height));
      const cv::Rect box = BoundingRect(footprint, 0);
      margin = options_.search_margin >= 0 ? options_.search_margin
                                           : std::max(256.0, 0.25 * std::max(box.width, box.height));
      const cv::Rect window = BoundingRect(footprint, margin) & ref_rect;
      if (window.area() > 0) {
        r.search_window = window;
        r.searched_by_georef = true;
        r.georef_ref_px_per_src_px = georef_scale;
      }
    }
    if (!r.searched_by_georef) r.failure = "SRC's own georeferencing does not overlap REF; searched all of REF";
  }

  // Coarse: both images reduced, then finer levels or other scales when that fails.
  if (progress) progress("coarse", 0, 1);
  Stopwatch coarse_time;
  CoarseTry coarse = CoarseSearch(&r, margin);
  r.coarse = std::move(coarse.match);
  r.seconds.coarse = coarse_time.seconds();
  const Homography& H = r.coarse.H;
  if (!r.coarse.success || !IsFinite(H)) {
    r.failure = "coarse match: " + (r.coarse.failure.empty() ? std::string("no model") : r.coarse.failure);
    if (r.coarse_attempts.size() > 1)
      r.failure +=
          " (and no verified match in " + std::to_string(r.coarse_attempts.size() - 1) + " further coarse attempts)";
    r.seconds.total = total.seconds();
    return r;
  }
  const cv::Point2d src_centre((r.src_size.width - 1) / 2.0, (r.src_size.height - 1) / 2.0);
  r.ref_px_per_src_px = LocalScale(H, src_centre);
  // REF pixels per pixel of the coarse match (the coarser of the two reduced images).
  const double coarse_ref_px = std::max(1.0 / coarse.ref_scale, r.ref_px_per_src_px / coarse.src_scale);

  if (options_.fine && coarse.reduced) FineStage(&r, progress);
  // The tiles' points, unless too few for the model: then the coarse model's lattice.
  const bool tiles_gave_points = static_cast<int>(r.points.size()) > MinimalGcps(options_.transform);
  if (!tiles_gave_points) {
    r.points.clear();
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

}  // namespace mapglue
