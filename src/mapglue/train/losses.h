// The losses of a training step (train/trainer.cc), one function each, built on the formulas of
// train/loss.h; the trainer weights them (train_config.h: LossWeights, TeacherOptions) and sums
// them. Tensors are on the training device unless said otherwise.
#pragma once

#include <torch/torch.h>

#include <array>
#include <cstdint>
#include <vector>

#include "mapglue/geometry/homography.h"
#include "mapglue/train/loss.h"

namespace mapglue {

// The matcher's loss of one pair: MatchingLoss (Eq. 13-14) on every supervised layer's log P,
// summed over the layers. layer_log_p: per layer [B, M', N'] (padded); the pair is batch row `i`
// with m and n real keypoints. *last: the terms of the last layer.
torch::Tensor MatcherLoss(const std::vector<torch::Tensor>& layer_log_p, int64_t i, int64_t m, int64_t n,
                          const torch::Tensor& positives, const torch::Tensor& negative, const LossOptions& options,
                          LossTerms* last);

// LightGlue's token-confidence loss of one pair, what adaptive depth and width (matcher_config.h:
// depth_confidence, width_confidence) need trained: for every layer l but the last, the binary
// cross-entropy of its confidences (sigmoid outputs from detached descriptors; confidence0[l]
// [B, M'], confidence1[l] [B, N'], padded) against whether each point's match under layer l's
// log P (its mutual nearest neighbour with exp(score) > threshold, or none) is the one under
// the last layer's. The mean over the m + n points, summed over the layers.
torch::Tensor ConfidenceLoss(const std::vector<torch::Tensor>& layer_log_p, const std::vector<torch::Tensor>& confidence0,
                             const std::vector<torch::Tensor>& confidence1, int64_t i, int64_t m, int64_t n,
                             double threshold);

// Eq. 13-14 on the dual softmax of the raw descriptors of a pair (before the matcher), a direct
// signal for the backbone and descriptor head. d0: [M, D], d1: [N, D] (M, N > 0);
// sim = <d0, d1> / temperature.
LossTerms DescriptorLoss(const torch::Tensor& d0, const torch::Tensor& d1, double temperature,
                         const torch::Tensor& positives, const torch::Tensor& negative, const LossOptions& options);

// Descriptor distillation of a pair: SimilarityDistillationLoss over the cells of both views
// together (the teacher's within- and cross-view structure), at most `max_cells` of them, evenly
// spaced. student0/1: [D, h, w] the pair's maps; teacher0/1: [Dt, h, w] the teacher's at the cell
// pixels.
torch::Tensor TeacherDescriptorLoss(const torch::Tensor& student0, const torch::Tensor& student1,
                                    const torch::Tensor& teacher0, const torch::Tensor& teacher1, int64_t max_cells,
                                    double temperature);

// Detector distillation: cross-entropy of the cell logits ([B, 65, h, w]) against the teacher's
// labels ([B, h, w] int64), the mean over the cells of each view that are not kIgnoredCell, summed
// over the views, halved (so it sums over pairs the mean of a pair's two views).
torch::Tensor TeacherDetectorLoss(const torch::Tensor& logits, const torch::Tensor& labels);

// The keypoints `keypoints` ([N, 2] float pixels, any device) projected by h, rounded; those that land
// outside the (8-aligned) area of a width x height view are dropped. Returns [P, 2] on `device`.
torch::Tensor ProjectedInside(const torch::Tensor& keypoints, const Homography& h, int64_t width, int64_t height,
                              const torch::Device& device);

// The detector's repeatability loss, gathered view by view. Every keypoint of the other view,
// projected into this one, pushes the cell it lands in towards the channel of the projected pixel,
// so each view's detector learns to fire where the other's fires on the same ground. Covisible
// keypoints with no keypoint of the other view within th_neg are pushed to the dustbin.
// Not the matched keypoints' own channels: that rewards whatever bin the detector already picks
// (the shipped detector collapsed to pixel (5, 7) of every cell that way). Not the projections of
// matched keypoints only either: a match needs a keypoint of this view within 3 px, so those
// projections cluster around the bins already in use.
class DetectorLoss {
 public:
  // One view: logits [65, h, w]; targets [P, 2] float pixels (ProjectedInside); keypoints [N, 2]
  // float pixels of the view; dustbin [N] bool, the keypoints pushed to the dustbin.
  void Add(const torch::Tensor& logits, const torch::Tensor& targets, const torch::Tensor& keypoints,
           const torch::Tensor& dustbin);
  // Balanced: the mean cross-entropy of the projected keypoints and that of the dustbin ones weigh
  // the same, 0.5 each (unbalanced, the detector collapses to the dustbin everywhere). A scalar
  // with `options` (dtype, device); a set with no rows adds nothing.
  torch::Tensor Loss(const torch::TensorOptions& options) const;

 private:
  std::array<std::vector<torch::Tensor>, 2> logits_, targets_;  // [0]: projected keypoints, [1]: dustbin
};

}  // namespace mapglue
