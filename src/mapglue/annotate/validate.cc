#include "mapglue/annotate/validate.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "mapglue/core/error.h"

namespace mapglue {

void ValidateOptions::Check() const {
  Require(std::isfinite(max_log10_nfa), "validate: max log10 NFA must be finite, got ", max_log10_nfa);
  Require(min_patches >= 5, "validate: min patches must be >= 5, got ", min_patches);
  Require(min_residual_px > 0, "validate: min residual must be > 0 px, got ", min_residual_px);
}

namespace {

double Log10Choose(int n, int k) {
  return (std::lgamma(n + 1.0) - std::lgamma(k + 1.0) - std::lgamma(n - k + 1.0)) / std::log(10.0);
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
  const auto matches = MatchPatches(L, R, H_R_from_L, matching);
  std::vector<double> residuals;
  for (const auto& m : matches)
    residuals.push_back(m.found ? cv::norm(m.shift) : std::numeric_limits<double>::infinity());
  v.nfa = Log10Nfa(residuals, matching.search_radius, options.min_residual_px);
  if (H_coarse && options.max_drift_px > 0 && v.drift_px > options.max_drift_px) {
    v.reason = cv::format("the homography moved the tile corners by %.1f px from the coarse one (limit %.1f px)",
                          v.drift_px, options.max_drift_px);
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
