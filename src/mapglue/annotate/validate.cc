#include "mapglue/annotate/validate.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "mapglue/core/error.h"
#include "mapglue/geometry/homography.h"

namespace mapglue {

void ValidateOptions::Check() const {
  Require(std::isfinite(max_log10_nfa), "validate: max log10 NFA must be finite, got ", max_log10_nfa);
  Require(min_patches >= 5, "validate: min patches must be >= 5, got ", min_patches);
  Require(min_residual_px > 0, "validate: min residual must be > 0 px, got ", min_residual_px);
  Require(std::isfinite(min_psr), "validate: min PSR must be finite, got ", min_psr);
  Require(sidelobe_radius_px > 0, "validate: sidelobe radius must be > 0 px, got ", sidelobe_radius_px);
  Require(max_offset_px > 0, "validate: max offset must be > 0 px, got ", max_offset_px);
  Require(std::isfinite(basin_px), "validate: basin must be finite, got ", basin_px);
  Require(min_score > -1 && min_score < 1, "validate: min score must be in (-1, 1), got ", min_score);
}

namespace {

double Log10Choose(int n, int k) {
  return (std::lgamma(n + 1.0) - std::lgamma(k + 1.0) - std::lgamma(n - k + 1.0)) / std::log(10.0);
}

// The dense tests (see validate.h); fills v's dense fields, returns the reason to reject ("" to
// accept).
std::string DenseChecks(const cv::Mat& L, const cv::Mat& R, const Homography& H, const RefineOptions& matching,
                        const ValidateOptions& options, ValidationResult* v) {
  constexpr int kDirections = 16;
  const RefineHomographyOptions dense = DenseTileOptions(matching);
  const cv::Mat fl = StructureFeatures(L, dense.feature_sigma, dense.feature_blur);
  const cv::Mat fr = StructureFeatures(R, dense.feature_sigma, dense.feature_blur);
  std::vector<Homography> hs{H};
  for (const double radius : {options.sidelobe_radius_px, 2 * options.sidelobe_radius_px})
    for (int k = 0; k < kDirections; ++k) {
      const double a = 2 * CV_PI * k / kDirections;
      hs.push_back(H * Translation(radius * std::cos(a), radius * std::sin(a)));
    }
  const std::vector<double> s = StructureScores(fl, fr, hs, StructureGuard(dense.feature_sigma, dense.feature_blur));
  v->score = s[0];
  double sum = 0, sum2 = 0;
  v->sidelobe_max = -1;
  for (size_t i = 1; i < s.size(); ++i) {
    sum += s[i];
    sum2 += s[i] * s[i];
    v->sidelobe_max = std::max(v->sidelobe_max, s[i]);
  }
  const double n = static_cast<double>(s.size() - 1);
  v->sidelobe_mean = sum / n;
  const double sd = std::sqrt(std::max(sum2 / n - v->sidelobe_mean * v->sidelobe_mean, 0.0));
  v->psr = (v->score - v->sidelobe_mean) / std::max(sd, 1e-6);
  // The fixed-point test: alignments from H and from H shifted by basin_px must all end near H.
  const double b = options.basin_px;
  std::vector<cv::Point2d> starts{{0, 0}};
  if (b > 0) starts.insert(starts.end(), {{b, 0}, {0, b}, {-b, 0}, {0, -b}});
  v->offset_px = 0;
  for (const auto& d : starts) {
    const RefineResult r = RefineTile(L, R, H * Translation(d.x, d.y), matching);
    if (!r.success) return "the dense alignment cannot test it: " + r.failure;
    v->offset_px = std::max(v->offset_px, CornerShift(H, r.H, L.size()));
  }
  if (v->score < options.min_score)
    return cv::format("the structure barely correlates at H (NCC %.3f < %.3f)", v->score, options.min_score);
  if (v->psr < options.min_psr)
    return cv::format(
        "no distinct peak at H: peak-to-sidelobe ratio %.2f < %.2f (NCC %.3f, sidelobes %.3f mean, "
        "%.3f max)",
        v->psr, options.min_psr, v->score, v->sidelobe_mean, v->sidelobe_max);
  if (v->offset_px > options.max_offset_px)
    return cv::format(
        "H is not the structure optimum of its neighbourhood: an alignment from H or from %.1f px "
        "around it ends %.2f px away (limit %.2f px)",
        options.basin_px, v->offset_px, options.max_offset_px);
  return "";
}

}  // namespace

NfaResult Log10Nfa(std::vector<double> residuals, int search_radius, double min_residual_px) {
  constexpr int kSample = 4;
  constexpr double kPi = 3.14159265358979323846;
  NfaResult r;
  r.n = static_cast<int>(residuals.size());
  r.log10_nfa = std::numeric_limits<double>::infinity();
  if (r.n <= kSample) return r;
  std::sort(residuals.begin(), residuals.end());
  const double area = (2.0 * search_radius + 1) * (2.0 * search_radius + 1);
  const double log10_tests = std::log10(static_cast<double>(r.n - kSample));
  for (int k = kSample + 1; k <= r.n; ++k) {
    const double e = residuals[k - 1];
    if (!std::isfinite(e)) break;
    const double alpha = std::min(1.0, kPi * std::pow(std::max(e, min_residual_px), 2) / area);
    const double v = log10_tests + Log10Choose(r.n, k) + Log10Choose(k, kSample) + (k - kSample) * std::log10(alpha);
    if (v < r.log10_nfa) {
      r.log10_nfa = v;
      r.k = k;
      r.epsilon_px = e;
    }
  }
  return r;
}

ValidationResult ValidateTile(const cv::Mat& L, const cv::Mat& R, const Homography& H_R_from_L,
                              const RefineOptions& matching, const ValidateOptions& options,
                              const Homography* H_coarse) {
  options.Check();
  ValidationResult v;
  if (H_coarse) v.drift_px = CornerShift(*H_coarse, H_R_from_L, L.size());
  const bool drifted = H_coarse && options.max_drift_px > 0 && v.drift_px > options.max_drift_px;
  const std::string drift_reason =
      cv::format("the homography moved the tile corners by %.1f px from the coarse one (limit %.1f px)", v.drift_px,
                 options.max_drift_px);
  if (matching.method == RefineMethod::kDense) {
    const std::string why = DenseChecks(L, R, H_R_from_L, matching, options, &v);
    v.accepted = !drifted && why.empty();
    v.reason = drifted      ? drift_reason
               : v.accepted ? cv::format("peak-to-sidelobe ratio %.1f (NCC %.3f), the optimum %.2f px away", v.psr,
                                         v.score, v.offset_px)
                            : why;
    return v;
  }
  const auto matches = MatchPatches(L, R, H_R_from_L, matching);
  std::vector<double> residuals;
  for (const auto& m : matches)
    residuals.push_back(m.found ? cv::norm(m.shift) : std::numeric_limits<double>::infinity());
  v.nfa = Log10Nfa(residuals, matching.search_radius, options.min_residual_px);
  if (drifted) {
    v.reason = drift_reason;
  } else if (v.nfa.n < options.min_patches) {
    v.reason = detail::Concat("only ", v.nfa.n, " patches with structure could be tested (need ", options.min_patches,
                              "): too little texture or overlap to decide");
  } else if (!(v.nfa.log10_nfa < options.max_log10_nfa)) {
    v.reason = cv::format("not meaningful: log10 NFA = %.2f >= %.2f (%d patches tested, best group %d within %.2f px)",
                          v.nfa.log10_nfa, options.max_log10_nfa, v.nfa.n, v.nfa.k, v.nfa.epsilon_px);
  } else {
    v.accepted = true;
    v.reason = cv::format("log10 NFA = %.1f: %d of %d patches within %.2f px", v.nfa.log10_nfa, v.nfa.k, v.nfa.n,
                          v.nfa.epsilon_px);
  }
  return v;
}

}  // namespace mapglue
