// The networks' forward passes as training needs them (train/trainer.cc): SuperPoint with its
// detector logits kept and under an optional CPU autocast, its keypoints on the current detector,
// and the frozen ALIKE teacher's targets.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <vector>

#include "mapglue/features/keypoint_config.h"
#include "mapglue/features/superpoint.h"
#include "mapglue/train/alike.h"

namespace mapglue {

// Dense outputs of SuperPoint with the detector logits kept (for the auxiliary losses).
struct BackboneOutput {
  torch::Tensor logits;       // [B, 65, H/8, W/8] float32
  torch::Tensor scores;       // [B, H, W] detached probabilities
  torch::Tensor descriptors;  // [B, 256, H/8, W/8] float32, L2-normalised
  torch::Tensor fine;         // [B, C, H, W] float32 fine features, with a fine matching head
};

// Each cell's distribution over its 64 pixels, whatever its dustbin ([B, 65, H/8, W/8] logits ->
// [B, H, W]): where in the cell the detector would put a keypoint, in [0, 1] and summing to 1 per
// cell, so a window's peakiness does not depend on how sure the detector is that the cell has one.
torch::Tensor CellPositions(const torch::Tensor& logits);

// Every cell's 64 pixel logits made (nearly) equal without changing which cells the detector
// prefers: the 64 pixel rows of convPb become copies of the one with the largest bias (for the
// shipped detector the collapsed pixel (5, 7), channel 61) plus noise of 1 % of its spread. Each
// cell's logsumexp then rises by log 64 everywhere, so the cells rank as before; within a cell the
// distribution is about uniform, where the gradient of a position loss is largest.
void ResetDetectorPositions(SuperPointNetImpl& net);

// image: [B, 1, H, W] gray in [0, 1]; bf16: the convolutions under CpuAutocast; `fine` (may be
// null) the fine matching head, run on the encoder's levels.
BackboneOutput RunBackbone(SuperPointNetImpl& net, const torch::Tensor& image, bool bf16, FineNetImpl* fine = nullptr);

// Keypoints of every view on the current detector (no gradient) with their descriptors (with
// gradient). image: [B, 1, H, W] the views; DetectKeypoints at threshold 0: always the top
// `max_keypoints` of the NMS survivors, so a detector that is still learning cannot starve the
// matcher of keypoints (the model's threshold applies at inference).
struct ViewKeypoints {
  std::vector<torch::Tensor> keypoints;    // per view [N_k, 2] float pixels
  std::vector<torch::Tensor> descriptors;  // per view [N_k, 256]
};
ViewKeypoints TrainingKeypoints(const BackboneOutput& backbone, const torch::Tensor& image,
                                const KeypointConfig& config, int max_keypoints);

// The bilinear value of a full-resolution map where SampleDescriptors reads each 8 x 8 cell
// (CellPixels): [B, D, H, W] -> [B, D, H/8, W/8], L2-normalised.
torch::Tensor AtCellPixels(const torch::Tensor& map);

// The teacher's targets for the views `image` ([B, 1, H, W] gray; the teacher sees the gray value
// in all three channels), without gradient. The detector's labels are made from `scores` by the
// trainer (per view, CellLabels; across the pair, CrossViewCellLabels).
struct TeacherTargets {
  torch::Tensor cells;   // [B, Dt, H/8, W/8] its descriptors at the cell pixels (AtCellPixels)
  torch::Tensor scores;  // [B, H, W] float its score map
};
TeacherTargets RunTeacher(ALNetImpl& teacher, const torch::Tensor& image, bool bf16);

}  // namespace mapglue
