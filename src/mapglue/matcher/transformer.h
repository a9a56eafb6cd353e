// LightGlue-compatible building blocks (Lindenberger et al. 2023), with submodules named as the
// reference so its converted checkpoints load by name: the learnable Fourier rotary encoding,
// self- and cross-attention blocks with masks, the assignment head and the token confidence.
// Attention is written with matmul (libtorch 1.13 has no fused attention).
#pragma once

#include <torch/torch.h>

#include <utility>

namespace mapglue {

// (kp - size / 2) / (max(size) / 2). keypoints: [B, N, 2] pixels; size: [B, 2] as (w, h).
torch::Tensor NormalizeKeypoints(const torch::Tensor& keypoints, const torch::Tensor& size);

// Rotary frequencies of normalised keypoints: [2, B, 1, N, head_dim] ([cos; sin], each of the
// head_dim / 2 frequencies repeated twice, interleaved).
class LearnableFourierPositionalEncodingImpl : public torch::nn::Module {
 public:
  LearnableFourierPositionalEncodingImpl(int dims, int head_dim);
  torch::Tensor forward(const torch::Tensor& normalized_keypoints);
  torch::nn::Linear Wr{nullptr};
};
TORCH_MODULE(LearnableFourierPositionalEncoding);

// t * cos + rotate_half(t) * sin, with rotate_half mapping pairs (t0, t1) to (-t1, t0).
// freqs: [2, B, 1, N, d]; t: [B, H, N, d].
torch::Tensor ApplyRotary(const torch::Tensor& freqs, const torch::Tensor& t);

// softmax(q k^T / sqrt(d) + masked) v. mask: broadcastable to [B, H, Nq, Nk] bool (true = attend)
// or undefined. Masked pairs get exactly zero weight; a fully masked row gives a zero message.
torch::Tensor Attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                        const torch::Tensor& mask);

// softmax(q k^T * scale + mask) v, computed over chunks of query rows small enough for the caches
// (the same numbers as one pass, up to rounding). mask: [B, 1 or H, Nq or 1, Nk] or undefined.
torch::Tensor ChunkedAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                               const torch::Tensor& mask, double scale);

// The same result as Attention() with the mask RadiusGraph(keypoints, eps), computed only over
// the pairs that can be within eps: points are bucketed in cells of eps px, and each cell's queries
// attend to the keys of its 3 x 3 cells. For one image (batch 1) without padding.
// q, k, v: [1, H, N, d]; keypoints: [1, N, 2] pixels.
torch::Tensor LocalAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                             const torch::Tensor& keypoints, double eps);

// softmax over the last dimension with masked entries at exactly zero weight. Overwrites `sim`.
// mask: broadcastable to sim, either bool (true = attend; fully masked rows give all-zero weights)
// or an additive bias from MaskToBias (one pass cheaper; used inside the network).
torch::Tensor MaskedSoftmax(torch::Tensor sim, const torch::Tensor& mask);

// 0 where `mask` is true and -inf elsewhere, in `dtype`; rows with no true entry get 0 everywhere
// (uniform weights over padding, finite, never used). Undefined in, undefined out.
torch::Tensor MaskToBias(const torch::Tensor& mask, torch::ScalarType dtype);

// Linear(2d, 2d) -> LayerNorm -> GELU -> Linear(2d, d), named ffn.0 / ffn.1 / ffn.3.
torch::nn::Sequential MakeFfn(int dim);
// A MakeFfn network on x, its layer norm computed in fp32 when x is bf16 (the same result as
// ffn->forward(x) up to bf16 rounding, and about 10x faster on the CPU).
torch::Tensor RunFfn(torch::nn::Sequential& ffn, const torch::Tensor& x);

class SelfBlockImpl : public torch::nn::Module {
 public:
  SelfBlockImpl(int dim, int heads);
  // x: [B, N, D]; encoding: [2, B, 1, N, D / H]; mask: [B, 1, N, N] or undefined.
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& encoding, const torch::Tensor& mask);
  // Self-attention restricted to keypoints within eps px (Eq. 5), by LocalAttention.
  torch::Tensor ForwardLocal(const torch::Tensor& x, const torch::Tensor& encoding, const torch::Tensor& keypoints,
                             double eps);
  int heads;
  torch::nn::Linear Wqkv{nullptr}, out_proj{nullptr};

 private:
  template <typename Attend>
  torch::Tensor Run(const torch::Tensor& x, const torch::Tensor& encoding, Attend&& attend);

 public:
  torch::nn::Sequential ffn{nullptr};
};
TORCH_MODULE(SelfBlock);

class CrossBlockImpl : public torch::nn::Module {
 public:
  CrossBlockImpl(int dim, int heads);
  // x0: [B, M, D], x1: [B, N, D]; mask01: [B, 1, M, N] (which of image 1 each point of image 0
  // attends to), mask10: [B, 1, N, M]; either undefined for dense attention.
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& x0, const torch::Tensor& x1,
                                                  const torch::Tensor& mask01, const torch::Tensor& mask10);
  int heads;
  torch::nn::Linear to_qk{nullptr}, to_v{nullptr}, to_out{nullptr};
  torch::nn::Sequential ffn{nullptr};
};
TORCH_MODULE(CrossBlock);

class TransformerLayerImpl : public torch::nn::Module {
 public:
  TransformerLayerImpl(int dim, int heads);
  SelfBlock self_attn{nullptr};
  CrossBlock cross_attn{nullptr};
};
TORCH_MODULE(TransformerLayer);

// The assignment head: final_proj (the Linear of the paper's Eq. 11) and LightGlue's matchability.
class MatchAssignmentImpl : public torch::nn::Module {
 public:
  explicit MatchAssignmentImpl(int dim);
  // <final_proj(x0), final_proj(x1)> / sqrt(d): [B, M, N].
  torch::Tensor Similarity(const torch::Tensor& x0, const torch::Tensor& x1);
  // LightGlue: [B, M+1, N+1] log assignment with dustbins from the matchability logits.
  torch::Tensor LogAssignment(const torch::Tensor& x0, const torch::Tensor& x1);
  // sigmoid(matchability(x)): [B, N].
  torch::Tensor Matchability(const torch::Tensor& x);
  torch::nn::Linear final_proj{nullptr}, matchability{nullptr};
};
TORCH_MODULE(MatchAssignment);

// Per-token confidence that the prediction will not change (LightGlue's early stopping).
class TokenConfidenceImpl : public torch::nn::Module {
 public:
  explicit TokenConfidenceImpl(int dim);
  torch::Tensor forward(const torch::Tensor& x);  // [B, N, D] -> [B, N]
  torch::nn::Sequential token{nullptr};
};
TORCH_MODULE(TokenConfidence);

// Log of the MapGlue dual softmax (Eq. 12): log softmax over rows + log softmax over columns of
// S [B, M, N]. valid0 [B, M], valid1 [B, N] (undefined = all valid) exclude padding.
torch::Tensor LogDualSoftmax(const torch::Tensor& sim, const torch::Tensor& valid0, const torch::Tensor& valid1);

// Mutual nearest neighbours of a [B, M, N] log score matrix with exp(score) > threshold (strict).
// Returns matches0 [B, M] (index or -1), matches1 [B, N], scores0 [B, M], scores1 [B, N]; scores
// are exp(score) for every mutual nearest neighbour (even below the threshold) and 0 otherwise,
// as LightGlue's filter_matches.
struct MutualMatches {
  torch::Tensor matches0, matches1, scores0, scores1;
};
MutualMatches FilterMatches(const torch::Tensor& log_scores, double threshold);

}  // namespace mapglue
