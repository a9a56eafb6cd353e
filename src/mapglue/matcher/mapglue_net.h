// The MapGlue matcher network (paper sections IV.C-D): L transformer layers of graph-restricted
// self- and cross-attention over keypoint descriptors, then the dual-softmax matching head
// (or LightGlue's assignment head). Submodules are named as LightGlue's, so with the graphs off and
// the LightGlue head selected a converted LightGlue checkpoint loads and reproduces it.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "mapglue/matcher/matcher_config.h"
#include "mapglue/matcher/transformer.h"
#include "mapglue/semantic/fusion.h"

namespace mapglue {

// Inputs of one batch. Shapes with B images pairs, M and N keypoints (padded when B > 1).
struct MatcherInput {
  torch::Tensor keypoints0, keypoints1;      // [B, M, 2], [B, N, 2] pixels
  torch::Tensor descriptors0, descriptors1;  // [B, M, input_dim], [B, N, input_dim]
  torch::Tensor image_size0, image_size1;    // [B, 2] as (w, h)
  torch::Tensor semantic0, semantic1;        // [B, M, Ds], [B, N, Ds] or undefined (FastMapGlue)
  torch::Tensor valid0, valid1;              // [B, M], [B, N] bool, or undefined (no padding)
};

struct MatcherOutput {
  // Head output of the last layer run: LightGlue head [B, M+1, N+1] log assignment; MapGlue head
  // [B, M, N] log P of Eq. 12.
  torch::Tensor log_scores;
  MutualMatches matches;                      // over the original (unpruned) indices
  torch::Tensor descriptors0, descriptors1;   // after the last layer run
  int layers_run = 0;
  // With record = true: per layer, the descriptors after it (for tests and training).
  std::vector<std::pair<torch::Tensor, torch::Tensor>> layer_descriptors;
  torch::Tensor encoding0, encoding1;         // rotary frequencies [2, B, 1, N, d/H]
};

class MapGlueNetImpl : public torch::nn::Module {
 public:
  explicit MapGlueNetImpl(const MatcherConfig& config);
  MatcherOutput forward(const MatcherInput& input, bool record = false);
  // The head's log scores for descriptors after some layer (deep supervision in training).
  torch::Tensor Head(int layer, const torch::Tensor& desc0, const torch::Tensor& desc1, const torch::Tensor& valid0,
                     const torch::Tensor& valid1);

  const MatcherConfig& config() const { return config_; }

  // The start of a training run: every residual branch (the last linear layer of each block's
  // MLP) zeroed, so that each layer passes its input through unchanged, and every head's
  // final_proj a scaled identity, so that the head's similarity is <d0, d1> / temperature. A fresh
  // matcher then equals the dual softmax of its input descriptors (mutual nearest neighbours with a
  // confidence) instead of noise, and learns from there. Matchability (LightGlue head) starts at
  // sigmoid(2) for every point. Without input_proj and fusion the input descriptors are the
  // backbone's.
  void InitForTraining(double temperature);

  // Runs the transformer layers in bfloat16 (their weights converted; the encoding, fusion and
  // head stay float32). On CPUs with AMX / AVX512-BF16 this is ~2-3x faster at a ~1 % relative
  // change of the descriptors. Call before moving the model to another device.
  void SetBFloat16(bool on);
  bool bfloat16() const { return bf16_; }

  SemanticFusion fusion{nullptr};         // only when semantic_dim > 0: d_sal = MLP([d_str, d_sem])
  torch::nn::Linear input_proj{nullptr};  // only when input_dim != descriptor_dim
  LearnableFourierPositionalEncoding posenc{nullptr};
  torch::nn::ModuleList transformers{nullptr}, log_assignment{nullptr}, token_confidence{nullptr};
  torch::Tensor confidence_thresholds;  // buffer [L]

 private:
  // Adaptive depth and width (LightGlue's check_if_stop and get_pruning_mask), from the token
  // confidences [B, N] of both images after `layer`:
  // whether enough of all num_points points are confident to stop after this layer (depth_confidence),
  bool CheckIfStop(const torch::Tensor& confidence0, const torch::Tensor& confidence1, int layer,
                   int64_t num_points);
  // and which points of one image stay in play [B, N] bool: those that may still match, and those
  // not yet confident (width_confidence).
  torch::Tensor PruningMask(const torch::Tensor& desc, const torch::Tensor& confidence, int layer);

  MatcherConfig config_;
  bool bf16_ = false;
};
TORCH_MODULE(MapGlueNet);

}  // namespace mapglue
