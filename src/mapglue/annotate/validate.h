// Check (paper III.B.2): is a tile pair aligned by its homography? Two tests, after the refine
// methods (annotate/refine.h):
//
// dense (default). H must be a distinct, local optimum of the structure agreement:
//   - peak: the structure NCC s(H) of L and R (align/refine_homography.h, StructureScores) is
//     compared with its sidelobes, s(H T(d)) for shifts d of L by r and 2 r px in 16 directions
//     (r = sidelobe_radius_px). Peak-to-sidelobe ratio PSR = (s(H) - mean) / std over the
//     sidelobes; a misaligned pair, or a tile on the slope of the peak, has no such peak;
//   - fixed point: the dense alignment (annotate/refine.h's passes) started at H, and started at H
//     shifted by basin_px in each of 4 directions, must each end within max_offset_px of H: H is
//     the one optimum of its neighbourhood. A tile a few pixels off its optimum is on the slope
//     and the alignment walks it up; a tile whose structure has several optima close together
//     (repeated streets, a seam) gives different answers from different starts and is rejected;
//   - s(H) >= min_score.
//
// patches: an a-contrario test in the spirit of Moisan and Stival (2004) of the patch
// correspondences of a tile pair under its homography.
//
// Background model H0: the tile pair is not aligned by H, so where template matching finds a patch
// is independent of where H predicts it: uniformly distributed over the search window of
// (2 r + 1)^2 px around the prediction. The probability that a patch lands within e px of its
// prediction is then alpha(e) = min(1, pi e^2 / (2 r + 1)^2). With n tested patches and e_k the k-th
// smallest residual, ORSA's count (H has 4 correspondences' worth of freedom, fitted to the data):
//   NFA(k) = (n - 4) C(n, k) C(k, 4) alpha(e_k)^(k - 4),   k = 5..n,
// and NFA = min_k NFA(k). The pair is meaningful (accepted) when NFA < 10^max_log10_nfa (1).
// Patches that found no peak (low score, peak on the border) count in n with an infinite residual.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/annotate/refine.h"
#include "mapglue/geometry/homography.h"

namespace mapglue {

struct ValidateOptions {
  // Dense.
  double min_psr = 2.0;             // peak-to-sidelobe ratio needed
  double sidelobe_radius_px = 6.0;  // r: sidelobes at r and 2 r px
  double max_offset_px = 1.0;       // alignments must end at most this far from H (mean corner distance)
  double basin_px = 3.0;            // the shifted starts (<= 0: only the start at H)
  // Structure NCC at H needed. Aligned tiles of the synthetic map/photo pair score 0.6-0.7; a
  // mismatched tile refined to a local optimum of its own scored 0.066 (PSR 2.8) there.
  double min_score = 0.1;
  // Patches.
  double max_log10_nfa = 0.0;  // accept when log10 NFA < this (NFA < 1)
  int min_patches = 8;         // fewer tested patches: not enough structure to decide
  // Both.
  // Reject when the homography moved the tile corners by more than this from the coarse one
  // (a refinement that ran away to another place); <= 0 disables.
  double max_drift_px = 16.0;
  double min_residual_px = 0.1;  // residuals are floored at this (sub-pixel peaks are not exact)
  void Check() const;
};

struct NfaResult {
  double log10_nfa = 0;   // +inf when nothing can be tested
  int n = 0;              // patches tested
  int k = 0;              // size of the most meaningful group
  double epsilon_px = 0;  // its largest residual
};

// log10 NFA of residuals (in px, in the frame of the search window of radius `search_radius`).
NfaResult Log10Nfa(std::vector<double> residuals, int search_radius, double min_residual_px = 0.1);

struct ValidationResult {
  bool accepted = false;
  std::string reason;  // why it was rejected, or a short summary when accepted
  // Dense.
  double score = 0;  // structure NCC at H
  double sidelobe_mean = 0, sidelobe_max = 0;
  double psr = 0;        // peak-to-sidelobe ratio
  double offset_px = 0;  // farthest end of the alignments from H (start at H and shifted starts)
  // Patches.
  NfaResult nfa;
  double drift_px = 0;  // mean corner move from the coarse homography
};

// Tests H by `matching.method` (dense: the peak and fixed-point tests; patches: matches the patches
// of L against R at H, no re-estimation, and computes their NFA). `H_coarse`, when given, enables
// the drift check.
ValidationResult ValidateTile(const cv::Mat& L, const cv::Mat& R, const Homography& H_R_from_L,
                              const RefineOptions& matching, const ValidateOptions& options = {},
                              const Homography* H_coarse = nullptr);

}  // namespace mapglue
