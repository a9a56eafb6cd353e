// The coarse search: SRC and REF (or its search window) matched whole at reduced resolution, then
// finer levels at the georeferencings' scale, or other scales when that scale is unknown.
#include <algorithm>
#include <cmath>
#include <limits>

#include "mapglue/core/error.h"
#include "mapglue/core/timer.h"
#include "mapglue/geometry/homography.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/register/register_internal.h"

namespace mapglue {

using namespace register_internal;

namespace {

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

}  // namespace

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

}  // namespace mapglue
