// Fine annotation (paper III.B.2): the tile homography is refined against the tile pair's
// modality-robust structure features. Two methods:
//   dense   (default): the dense alignment of align/refine_homography.h, every structured pixel of
//           L fitted at once, coarse to fine, re-run from its own result until it stops moving;
//   patches: iterative template matching of structure patches on a grid, re-estimating the tile
//           homography from the patch matches each time (the paper's description; on real
//           map/photo tiles few single patches find a clear peak, see the README).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/align/refine_homography.h"
#include "mapglue/align/structure.h"  // StructureFeatures, CornerShift
#include "mapglue/geometry/homography.h"

namespace mapglue {

enum class RefineMethod { kDense, kPatches };

// "dense" / "patches"; throws Error for anything else.
RefineMethod ParseRefineMethod(const std::string& name);
std::string RefineMethodName(RefineMethod method);

struct RefineOptions {
  RefineMethod method = RefineMethod::kDense;
  // Both methods.
  int search_radius = 12;      // largest displacement searched (px, in the L frame); dense: largest move
  int max_iterations = 8;      // patches: template-matching rounds; dense: alignment passes
  double converge_px = 0.2;    // stop when the update moves the tile corners less than this (mean)
  double feature_sigma = 0.7;  // Gaussian smoothing before the gradients
  double feature_blur = 1.0;   // Gaussian smoothing of the features (px)
  // Patches only.
  int patch_size = 64;            // template side (L pixels)
  int patch_step = 32;            // spacing of the patch grid
  double min_score = 0.6;         // NCC peak below this: the patch gives no correspondence
  double min_structure = 0.02;    // template feature energy below this (relative): flat, not tested
  double ransac_threshold = 1.0;  // px, robust fit of the correction
  int min_matches = 8;
  // false: each iteration fits a full homography to the patch matches (RANSAC, then least squares
  // on the inliers). true: an affine correction C in R pixels (H <- C H) that keeps the perspective
  // part of the input H (stabler with few patches, but cannot fix a perspective error).
  bool affine_correction = false;
  void Check() const;
};

// One patch of the grid.
struct PatchMatch {
  cv::Point2d src;      // patch centre in L
  cv::Point2d ref;      // where it was found, in R pixels
  cv::Point2d shift;    // displacement found in the L frame (relative to the current H)
  double score = 0;     // NCC peak
  bool found = false;   // a usable correspondence (score, peak not on the search border)
  bool inlier = false;  // of the last robust fit
  double residual = 0;  // |H src - ref| in R pixels after the fit (infinity when not found)
};

// Matches every textured patch of L against R warped into the L frame by H_R_from_L, searching
// +-search_radius. Patches whose search area leaves R are not tested.
std::vector<PatchMatch> MatchPatches(const cv::Mat& L, const cv::Mat& R, const Homography& H_R_from_L,
                                     const RefineOptions& options);

struct RefineResult {
  bool success = false;
  std::string failure;
  Homography H = Homography::eye();  // refined H_R_from_L (the input H when it failed)
  int iterations = 0;                // patches: rounds; dense: alignment passes
  double last_update_px = 0;         // mean corner move of the last iteration
  double total_update_px = 0;        // mean corner move from the input H to the result
  // Dense: structured samples of L used, and the structure NCC at the input and at the result.
  int num_samples = 0;
  double score_before = 0, score_after = 0;
  // Patches: the grid's patches and their matches.
  int num_patches = 0;  // patches tested
  int num_matches = 0;  // usable correspondences of the last iteration
  int num_inliers = 0;
  double residual_rms_px = 0;  // over the inliers of the last iteration
  std::vector<PatchMatch> matches;
};

// Refines H_R_from_L by `options.method`. Dense: fails (the tile is rejected) when the tile has too
// little structure, the problem is degenerate or the alignment runs more than `search_radius` px
// away; when the alignment finds nothing that scores better than the input, the input is kept and
// the refinement succeeds with it (validation then decides).
RefineResult RefineTile(const cv::Mat& L, const cv::Mat& R, const Homography& H_R_from_L,
                        const RefineOptions& options = {});

// The dense alignment's options for a tile refinement with `options` (features, largest move).
RefineHomographyOptions DenseTileOptions(const RefineOptions& options);

}  // namespace mapglue
