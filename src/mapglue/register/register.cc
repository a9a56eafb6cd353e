#include "mapglue/register/register.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/json_util.h"
#include "mapglue/core/timer.h"
#include "mapglue/geometry/homography.h"
#include "mapglue/geometry/metrics.h"

namespace mapglue {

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

// Longer side at most `side`, for LoadOptions::max_side (0: full resolution).
int MaxSideFor(const cv::Rect& window, double scale) {
  if (scale >= 1) return 0;
  return std::max(16, static_cast<int>(std::ceil(std::max(window.width, window.height) * scale)));
}

// Log10MatchNfa of a match's agreement with its final H (in the matched images' pixels, at the
// estimator's threshold); +inf without a verified H.
double MatchNfa(const MatchResult& m) {
  if (!m.success) return std::numeric_limits<double>::infinity();
  const PairResult& p = m.registration;
  const double t = m.options.ransac.threshold;
  const int agreeing = CountBelow(ReprojectionErrors(p.homography.H, p.points0, p.points1), t);
  return Log10MatchNfa(static_cast<int>(p.points0.size()), agreeing, t, m.matched1.rgb.size());
}

// Turns a coarse match into a failure when its scale at SRC's centre is off the georeferencings'
// (`georef_scale` REF px per SRC px; 0: unknown) by more than `tolerance` times (0: no check).
void RefuseOffScale(MatchResult* m, const cv::Size& src_size, double georef_scale, double tolerance) {
  if (!m->success || georef_scale <= 0 || tolerance <= 0) return;
  const double s = LocalScale(m->H, cv::Point2d((src_size.width - 1) / 2.0, (src_size.height - 1) / 2.0));
  if (std::isfinite(s) && std::abs(std::log(s / georef_scale)) <= std::log(tolerance)) return;
  m->success = false;
  m->failure = detail::Concat("its scale, ", s, " REF px per SRC px, is not within ", tolerance,
                              "x of the georeferencings' ", georef_scale);
}

// The power of two nearest `x` in log scale (x > 0).
double NearestPowerOfTwo(double x) {
  return std::pow(2.0, std::round(std::log2(x)));
}

// Windows of side 2g every g px along a length: their origins (the last reaching the end).
std::vector<int> GridOrigins(int length, int g) {
  std::vector<int> o = {0};
  while (o.back() + 2 * g < length) o.push_back(o.back() + g);
  return o;
}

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

// A coarse match found by one attempt, and what its images were read at.
struct Registrar::CoarseTry {
  MatchResult match;
  double log10_nfa = std::numeric_limits<double>::infinity();
  double src_scale = 1, ref_scale = 1;  // matched px per SRC / REF px
  bool reduced = false;                 // SRC or REF seen reduced or in part: the fine stage has work
};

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

Registrar::CoarseTry Registrar::WholeAttempt(RegisterResult* r) {
  const double georef_scale = r->georef_ref_px_per_src_px;
  // With both georeferencings, both are read at one ground resolution (the matcher then sees one
  // scale), the larger of SRC and REF's window at coarse_side; otherwise each at coarse_side.
  Stopwatch watch;
  int src_side = options_.coarse_side, ref_side = options_.coarse_side;
  if (r->searched_by_georef && georef_scale > 0) {
    const double src_longer = std::max(r->src_size.width, r->src_size.height);
    const double window_longer = std::max(r->search_window.width, r->search_window.height);
    const double f = std::min(1.0, options_.coarse_side / std::max(src_longer, window_longer / georef_scale));
    src_side = std::max(64, static_cast<int>(std::ceil(src_longer * f)));
    ref_side = std::max(64, static_cast<int>(std::ceil(window_longer * f / georef_scale)));
  }
  LoadOptions load;
  load.max_side = std::min(src_side, options_.coarse_side);
  load.max_pixels = 1e12;
  const Image src_coarse = LoadImage(r->src, load);
  const auto ref_coarse =
      ReferenceImage(r->ref, r->search_window, r->ref_size, std::min(ref_side, options_.coarse_side));
  CoarseTry t;
  t.match = coarse_.Match(src_coarse, *ref_coarse, ReferenceFeatures(coarse_, *ref_coarse, r, r->search_window));
  RefuseOffScale(&t.match, r->src_size, r->georef_ref_px_per_src_px, options_.georef_scale_tolerance);
  t.log10_nfa = MatchNfa(t.match);
  t.src_scale = src_coarse.from_original(0, 0);
  t.ref_scale = ref_coarse->from_original(0, 0);
  t.reduced = src_coarse.size() != r->src_size || ref_coarse->size() != r->search_window.size();
  CoarseAttempt a;
  a.kind = "whole";
  a.ref_px_per_px = 1.0 / t.ref_scale;
  a.src_window = cv::Rect(cv::Point(), r->src_size);
  a.windows = 1;
  a.verified = t.match.success;
  a.log10_nfa = std::isfinite(t.log10_nfa) ? t.log10_nfa : 0;
  a.ref_window = r->search_window;
  a.note = t.match.failure;
  a.seconds = watch.seconds();
  r->coarse_attempts.push_back(a);
  return t;
}

Registrar::CoarseTry Registrar::GridAttempt(RegisterResult* r, const std::string& kind, double scale, double d,
                                            double margin) {
  Stopwatch watch;
  CoarseAttempt a;
  a.kind = kind;
  a.scale = scale;
  a.ref_px_per_px = d;
  const int half = options_.coarse_side / 2;
  const double f = scale / d;  // matched px per SRC px
  // SRC whole when it fits half a window, else its centre.
  const int cw = std::min(r->src_size.width, static_cast<int>(std::ceil(half / f)));
  const int ch = std::min(r->src_size.height, static_cast<int>(std::ceil(half / f)));
  a.src_window = cv::Rect((r->src_size.width - cw) / 2, (r->src_size.height - ch) / 2, cw, ch);
  LoadOptions load;
  if (a.src_window.size() != r->src_size) load.window = a.src_window;
  load.max_side = MaxSideFor(a.src_window, f);
  load.max_pixels = 1e12;
  const Image src = LoadImage(r->src, load);
  // Where SRC's window should lie in REF (with SRC's georeferencing; else anywhere).
  const cv::Rect ref_rect(cv::Point(), r->ref_size);
  cv::Point2d hint((r->ref_size.width - 1) / 2.0, (r->ref_size.height - 1) / 2.0);
  double reach = std::numeric_limits<double>::infinity();  // how far from `hint` its centre may be
  if (r->searched_by_georef) {
    const auto footprint = PixelsThroughGeoreference(r->src, r->ref, Outline(Extent(a.src_window)));
    if (!footprint.empty()) {
      const cv::Rect box = BoundingRect(footprint, 0);
      hint = cv::Point2d(box.x + box.width / 2.0, box.y + box.height / 2.0);
      reach = margin;
    }
  }
  // REF windows of 2g px every g px; window i's central part (which holds every footprint of
  // g px centred in it) is [i g + g / 2, i g + 3 g / 2), the first and last open-ended.
  const int g = std::max(16, static_cast<int>(std::lround(half * d)));
  const std::vector<int> ox = GridOrigins(r->ref_size.width, g), oy = GridOrigins(r->ref_size.height, g);
  auto central = [&](const std::vector<int>& o, size_t i, double centre) {
    const double lo = i == 0 ? -1e300 : o[i] + g / 2.0, hi = i + 1 == o.size() ? 1e300 : o[i] + 1.5 * g;
    return centre + reach >= lo && centre - reach < hi;
  };
  std::vector<cv::Rect> windows;
  for (size_t j = 0; j < oy.size(); ++j)
    for (size_t i = 0; i < ox.size(); ++i)
      if (central(ox, i, hint.x) && central(oy, j, hint.y))
        windows.push_back(cv::Rect(ox[i], oy[j], 2 * g, 2 * g) & ref_rect);
  std::stable_sort(windows.begin(), windows.end(), [&](const cv::Rect& p, const cv::Rect& q) {
    return cv::norm(cv::Point2d(p.x + p.width / 2.0, p.y + p.height / 2.0) - hint) <
           cv::norm(cv::Point2d(q.x + q.width / 2.0, q.y + q.height / 2.0) - hint);
  });
  if (static_cast<int>(windows.size()) > options_.coarse_windows) windows.resize(options_.coarse_windows);
  CoarseTry best;
  for (const cv::Rect& w : windows) {
    const auto image = ReferenceImage(r->ref, w, r->ref_size, MaxSideFor(w, 1.0 / d));
    MatchResult m = coarse_.Match(src, *image, ReferenceFeatures(coarse_, *image, r, w));
    RefuseOffScale(&m, r->src_size, r->georef_ref_px_per_src_px, options_.georef_scale_tolerance);
    ++a.windows;
    const double nfa = MatchNfa(m);
    if (nfa < best.log10_nfa || a.windows == 1) {
      best.match = std::move(m);
      best.log10_nfa = nfa;
      best.src_scale = src.from_original(0, 0);
      best.ref_scale = image->from_original(0, 0);
      a.ref_window = w;
    }
  }
  best.reduced = true;
  a.verified = best.match.success;
  a.log10_nfa = std::isfinite(best.log10_nfa) ? best.log10_nfa : 0;
  if (!a.verified) a.note = windows.empty() ? "no REF window" : "no window verified";
  a.seconds = watch.seconds();
  r->coarse_attempts.push_back(a);
  return best;
}

Registrar::CoarseTry Registrar::CoarseSearch(RegisterResult* r, double margin) {
  const double georef_scale = r->georef_ref_px_per_src_px;
  CoarseTry best = WholeAttempt(r);
  if (best.match.success) return best;
  const int half = options_.coarse_side / 2;
  auto skip = [&](const std::string& kind, double scale, double d, const std::string& why) {
    CoarseAttempt a;
    a.kind = kind;
    a.scale = scale;
    a.ref_px_per_px = d;
    a.note = why;
    r->coarse_attempts.push_back(a);
  };
  auto keep = [&](CoarseTry t) {
    if (t.match.success && t.log10_nfa < best.log10_nfa) best = std::move(t);
  };
  const double first_d = 1.0 / best.ref_scale;
  if (r->searched_by_georef && georef_scale > 0) {
    // Finer levels at the known scale: REF px per matched px a power of two, halving, down to
    // full resolution of the finer of the two.
    const double floor_d = std::max(1.0, georef_scale);
    double d = std::pow(2.0, std::floor(std::log2(first_d / 1.4)));
    const int levels = first_d > floor_d * 1.05 ? options_.coarse_levels : 0;  // else it was at full resolution
    for (int level = 0; level < levels && !best.match.success; ++level) {
      if (d < floor_d * 0.999) {
        if (level > 0 && d * 2 <= floor_d * 1.001) break;
        d = floor_d;
      }
      keep(GridAttempt(r, "level", georef_scale, d, margin));
      d /= 2;
    }
    return best;
  }
  // Scale search: the first match assumed SRC to be seen at src_scale / ref_scale REF px per SRC px.
  const double assumed = best.src_scale / best.ref_scale;
  const double src_longer = std::max(r->src_size.width, r->src_size.height);
  for (const double s : options_.scales) {
    if (std::abs(std::log2(s / assumed)) < 0.5) {
      skip("scale", s, 0, "tried by the first match");
      continue;
    }
    // SRC whole at half a window, REF at a power of two; coarser until the windows are few enough.
    double d =
        std::max(NearestPowerOfTwo(s * src_longer / half), std::pow(2.0, std::ceil(std::log2(std::max(1.0, s)))));
    auto count = [&](double dd) {
      const int g = std::max(16, static_cast<int>(std::lround(half * dd)));
      return GridOrigins(r->ref_size.width, g).size() * GridOrigins(r->ref_size.height, g).size();
    };
    while (static_cast<int>(count(d)) > options_.coarse_windows) d *= 2;
    if (src_longer * s / d < 64) {
      skip("scale", s, d, "SRC would be under 64 px at this scale with at most coarse_windows REF windows");
      continue;
    }
    keep(GridAttempt(r, "scale", s, d, margin));
  }
  return best;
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
