// MobileSAM's image encoder: TinyViT-5M (Wu et al. 2022) with SAM's neck, as in MobileSAM's
// tiny_vit_sam.py. One module per reference class, with the reference attribute names, so
// `mobile_sam.pt`'s `image_encoder.*` tensors load by name. The encoder is frozen: batch norm always
// uses its stored statistics, whatever the module's training flag.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

namespace mapglue {

// conv (no bias) + BatchNorm2d (eps 1e-5, stored statistics). Submodules `c`, `bn`.
class Conv2dBNImpl : public torch::nn::Module {
 public:
  Conv2dBNImpl(int in, int out, int kernel = 1, int stride = 1, int pad = 0, int groups = 1);
  torch::Tensor forward(const torch::Tensor& x);  // [B, in, H, W] -> [B, out, H', W']

  torch::nn::Conv2d c{nullptr};
  torch::nn::BatchNorm2d bn{nullptr};
};
TORCH_MODULE(Conv2dBN);

// Two stride-2 3x3 Conv2dBN with GELU between (`seq.0`, `seq.2`): [B, 3, H, W] -> [B, dim, H/4, W/4].
class PatchEmbedImpl : public torch::nn::Module {
 public:
  PatchEmbedImpl(int in, int dim);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::Sequential seq{nullptr};
};
TORCH_MODULE(PatchEmbed);

// Inverted residual: 1x1 expand + GELU, depthwise 3x3 + GELU, 1x1, += input, GELU. [B, C, H, W].
class MBConvImpl : public torch::nn::Module {
 public:
  MBConvImpl(int dim, double expand_ratio);
  torch::Tensor forward(const torch::Tensor& x);

  Conv2dBN conv1{nullptr}, conv2{nullptr}, conv3{nullptr};
};
TORCH_MODULE(MBConv);

// 1x1 + GELU, depthwise 3x3 (stride 2; 1 when out_dim is 320, 448 or 576, as the reference) + GELU,
// 1x1. Input [B, dim, H, W] or tokens [B, H*W, dim] of the grid `resolution`; returns tokens
// [B, H'*W', out_dim] in row-major order.
class PatchMergingImpl : public torch::nn::Module {
 public:
  PatchMergingImpl(int resolution, int dim, int out_dim);
  torch::Tensor forward(const torch::Tensor& x);

  int resolution;
  Conv2dBN conv1{nullptr}, conv2{nullptr}, conv3{nullptr};
};
TORCH_MODULE(PatchMerging);

// Stage 0: MBConv blocks then a PatchMerging. [B, dim, R, R] -> tokens [B, (R/2)^2, out_dim].
class ConvLayerImpl : public torch::nn::Module {
 public:
  ConvLayerImpl(int dim, int resolution, int depth, int out_dim, double expand_ratio);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::ModuleList blocks{nullptr};
  PatchMerging downsample{nullptr};
};
TORCH_MODULE(ConvLayer);

// Multi-head self-attention within one window, with a learned bias per head and per (|dy|, |dx|)
// offset: `attention_biases` [heads, ws*ws], gathered through an index rebuilt at construction
// (non-persistent in the reference, so not a buffer here). LayerNorm first. [B, ws*ws, dim].
class AttentionImpl : public torch::nn::Module {
 public:
  AttentionImpl(int dim, int key_dim, int heads, int window);
  torch::Tensor forward(const torch::Tensor& x);

  int heads, key_dim;
  double scale;
  torch::nn::LayerNorm norm{nullptr};
  torch::nn::Linear qkv{nullptr}, proj{nullptr};
  torch::Tensor attention_biases;
  torch::Tensor bias_index;  // [N, N] int64: |y1 - y2| * ws + |x1 - x2|
};
TORCH_MODULE(Attention);

// LayerNorm -> fc1 -> GELU -> fc2. [..., dim].
class MlpImpl : public torch::nn::Module {
 public:
  MlpImpl(int dim, int hidden);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::LayerNorm norm{nullptr};
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(Mlp);

// x + windowed attention (grid zero-padded to a multiple of the window before the attention's
// LayerNorm, padded tokens not masked, output cropped), then depthwise 3x3 `local_conv` (no
// residual), then x + mlp(x). Tokens [B, R*R, dim] of the grid `resolution`.
class TinyViTBlockImpl : public torch::nn::Module {
 public:
  TinyViTBlockImpl(int dim, int resolution, int heads, int window, double mlp_ratio);
  torch::Tensor forward(const torch::Tensor& x);

  int dim, resolution, window;
  Attention attn{nullptr};
  Mlp mlp{nullptr};
  Conv2dBN local_conv{nullptr};
};
TORCH_MODULE(TinyViTBlock);

// Stages 1-3: TinyViT blocks, then an optional PatchMerging (out_dim 0: none).
class BasicLayerImpl : public torch::nn::Module {
 public:
  BasicLayerImpl(int dim, int resolution, int depth, int heads, int window, double mlp_ratio, int out_dim);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::ModuleList blocks{nullptr};
  PatchMerging downsample{nullptr};
};
TORCH_MODULE(BasicLayer);

// SAM's LayerNorm2d: normalises over channels of [B, C, H, W] (eps 1e-6), then weight/bias per channel.
class LayerNorm2dImpl : public torch::nn::Module {
 public:
  explicit LayerNorm2dImpl(int channels, double eps = 1e-6);
  torch::Tensor forward(const torch::Tensor& x);

  double eps;
  torch::Tensor weight, bias;
};
TORCH_MODULE(LayerNorm2d);

// TinyViT-5M as MobileSAM builds it (img_size 1024, embed dims 64/128/160/320, depths 2/2/6/2,
// heads 2/4/5/10, windows 7/7/14/7, mlp ratio 4, MBConv expand ratio 4) with the neck
// 1x1 conv 320->256, LayerNorm2d, 3x3 conv 256->256, LayerNorm2d (`neck.0` .. `neck.3`).
// TinyViT's classifier head (`norm_head`, `head`) is not used by SAM and not built: load with
// TinyViTUnusedTensors() as the ignore list.
class TinyViTImpl : public torch::nn::Module {
 public:
  TinyViTImpl();

  // x: [B, 3, 1024, 1024] preprocessed (SamPreprocess). Returns [B, 256, 64, 64]. When `stages` is
  // non-null it receives the outputs of patch_embed ([B, 64, 256, 256]) and layers.0 .. layers.3
  // (tokens [B, 128*128, 128], [B, 64*64, 160], [B, 64*64, 320], [B, 64*64, 320]).
  torch::Tensor forward(const torch::Tensor& x, std::vector<torch::Tensor>* stages = nullptr);

  static constexpr int kImageSize = 1024, kEmbedSize = 64, kEmbedDim = 256, kStride = 16;

  PatchEmbed patch_embed{nullptr};
  torch::nn::ModuleList layers{nullptr};
  torch::nn::Sequential neck{nullptr};
};
TORCH_MODULE(TinyViT);

// Tensor-name prefixes (after `image_encoder.`) of a MobileSAM checkpoint that the encoder ignores.
inline const std::vector<std::string>& TinyViTUnusedTensors() {
  static const std::vector<std::string> names = {"head.", "norm_head."};
  return names;
}

}  // namespace mapglue
