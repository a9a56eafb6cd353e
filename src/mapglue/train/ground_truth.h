// Ground-truth correspondences between two keypoint sets from a homography (paper section IV.E):
// bidirectional reprojection with a positive threshold (3 px) and a negative threshold (6 px).
#pragma once

#include <torch/torch.h>

#include "mapglue/geometry/homography.h"

namespace mapglue {

struct GroundTruthOptions {
  double positive_threshold = 3;  // th_pos, px: both reprojection distances below it
  double negative_threshold = 6;  // th_neg, px: the smaller reprojection distance above it
  void Check() const;
};

// With d01(i, j) = |H kp0_i - kp1_j| (in image1) and d10(i, j) = |kp0_i - H^-1 kp1_j| (in image0):
//   positive (i, j): d01 < th_pos and d10 < th_pos, j = argmin_j' d01(i, j') and i = argmin_i' d10(i', j)
//                    (mutual nearest by reprojection distance);
//   negative (i, j): min(d01, d10) > th_neg;
//   ignored:         everything else (ambiguous, or near but not the mutual nearest).
struct GroundTruth {
  torch::Tensor positives;   // [P, 2] int64 (i, j)
  torch::Tensor negative;    // [M, N] bool
  torch::Tensor unmatched0;  // [M] bool: every (i, j) is negative (no keypoint of image1 within th_neg)
  torch::Tensor unmatched1;  // [N] bool
  torch::Tensor covisible0;  // [M] bool: H kp0_i falls inside image1 (size1)
  torch::Tensor covisible1;  // [N] bool: H^-1 kp1_j falls inside image0 (size0)
};

// Maps points [N, 2] (float, pixels) by h; points mapped to or behind infinity become (inf, inf).
torch::Tensor ProjectPoints(const torch::Tensor& points, const Homography& h);

// kp0 [M, 2], kp1 [N, 2] float pixels (CPU); sizes as (w, h) for the covisibility masks.
GroundTruth ComputeGroundTruth(const torch::Tensor& kp0, const torch::Tensor& kp1, const Homography& h_1_from_0,
                               const cv::Size& size0, const cv::Size& size1, const GroundTruthOptions& options = {});

}  // namespace mapglue
