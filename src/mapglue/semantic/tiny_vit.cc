#include <torch/torch.h>

#include "mapglue/semantic/tiny_vit.h"

#include <cmath>
#include <cstdlib>

#include "mapglue/core/error.h"

namespace mapglue {

namespace {

torch::Tensor Gelu(const torch::Tensor& x) { return torch::gelu(x, "none"); }  // exact erf form

}  // namespace

Conv2dBNImpl::Conv2dBNImpl(int in, int out, int kernel, int stride, int pad, int groups) {
  c = register_module(
      "c", torch::nn::Conv2d(
               torch::nn::Conv2dOptions(in, out, kernel).stride(stride).padding(pad).groups(groups).bias(false)));
  bn = register_module("bn", torch::nn::BatchNorm2d(torch::nn::BatchNorm2dOptions(out).eps(1e-5)));
}

torch::Tensor Conv2dBNImpl::forward(const torch::Tensor& x) {
  const auto& o = bn->options;
  return torch::batch_norm(c->forward(x), bn->weight, bn->bias, bn->running_mean, bn->running_var,
                           /*training=*/false, o.momentum().value_or(0.1), o.eps(), /*cudnn_enabled=*/true);
}

PatchEmbedImpl::PatchEmbedImpl(int in, int dim) {
  seq = register_module("seq", torch::nn::Sequential(Conv2dBN(in, dim / 2, 3, 2, 1), torch::nn::GELU(),
                                                     Conv2dBN(dim / 2, dim, 3, 2, 1)));
}

torch::Tensor PatchEmbedImpl::forward(const torch::Tensor& x) { return seq->forward(x); }

MBConvImpl::MBConvImpl(int dim, double expand_ratio) {
  const int hidden = static_cast<int>(dim * expand_ratio);
  conv1 = register_module("conv1", Conv2dBN(dim, hidden, 1));
  conv2 = register_module("conv2", Conv2dBN(hidden, hidden, 3, 1, 1, hidden));
  conv3 = register_module("conv3", Conv2dBN(hidden, dim, 1));
}

torch::Tensor MBConvImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = Gelu(conv1->forward(x));
  y = Gelu(conv2->forward(y));
  return Gelu(conv3->forward(y) + x);
}

PatchMergingImpl::PatchMergingImpl(int resolution, int dim, int out_dim) : resolution(resolution) {
  const int stride = (out_dim == 320 || out_dim == 448 || out_dim == 576) ? 1 : 2;
  conv1 = register_module("conv1", Conv2dBN(dim, out_dim, 1));
  conv2 = register_module("conv2", Conv2dBN(out_dim, out_dim, 3, stride, 1, out_dim));
  conv3 = register_module("conv3", Conv2dBN(out_dim, out_dim, 1));
}

torch::Tensor PatchMergingImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = x;
  if (x.dim() == 3) y = x.reshape({x.size(0), resolution, resolution, -1}).permute({0, 3, 1, 2});
  y = Gelu(conv1->forward(y));
  y = Gelu(conv2->forward(y));
  return conv3->forward(y).flatten(2).transpose(1, 2);
}

ConvLayerImpl::ConvLayerImpl(int dim, int resolution, int depth, int out_dim, double expand_ratio) {
  blocks = register_module("blocks", torch::nn::ModuleList());
  for (int i = 0; i < depth; ++i) blocks->push_back(MBConv(dim, expand_ratio));
  downsample = register_module("downsample", PatchMerging(resolution, dim, out_dim));
}

torch::Tensor ConvLayerImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = x;
  for (const auto& block : *blocks) y = block->as<MBConvImpl>()->forward(y);
  return downsample->forward(y);
}

AttentionImpl::AttentionImpl(int dim, int key_dim, int heads, int window)
    : heads(heads), key_dim(key_dim), scale(1.0 / std::sqrt(static_cast<double>(key_dim))) {
  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim}).eps(1e-5)));
  qkv = register_module("qkv", torch::nn::Linear(dim, 3 * key_dim * heads));
  proj = register_module("proj", torch::nn::Linear(key_dim * heads, dim));
  const int n = window * window;
  attention_biases = register_parameter("attention_biases", torch::zeros({heads, n}));
  // The reference numbers offsets in order of first appearance, which for (0, 0) against every
  // point in raster order is |dy| * ws + |dx|.
  bias_index = torch::empty({n, n}, torch::kInt64);
  auto index = bias_index.accessor<int64_t, 2>();
  for (int a = 0; a < n; ++a)
    for (int b = 0; b < n; ++b)
      index[a][b] = std::abs(a / window - b / window) * window + std::abs(a % window - b % window);
}

torch::Tensor AttentionImpl::forward(const torch::Tensor& x) {
  const int64_t batch = x.size(0), n = x.size(1);
  Require(n == bias_index.size(0), "TinyViT attention: expected ", bias_index.size(0), " tokens, got ", n);
  if (bias_index.device() != attention_biases.device()) bias_index = bias_index.to(attention_biases.device());
  // Per head a [q | k | v] layout of key_dim each.
  const torch::Tensor t = qkv->forward(norm->forward(x)).view({batch, n, heads, 3 * key_dim});
  const torch::Tensor q = t.slice(3, 0, key_dim).permute({0, 2, 1, 3});
  const torch::Tensor k = t.slice(3, key_dim, 2 * key_dim).permute({0, 2, 1, 3});
  const torch::Tensor v = t.slice(3, 2 * key_dim, 3 * key_dim).permute({0, 2, 1, 3});
  const torch::Tensor bias = attention_biases.index_select(1, bias_index.flatten()).view({heads, n, n});
  const torch::Tensor attn = (torch::matmul(q, k.transpose(-2, -1)) * scale + bias).softmax(-1);
  return proj->forward(torch::matmul(attn, v).transpose(1, 2).reshape({batch, n, heads * key_dim}));
}

MlpImpl::MlpImpl(int dim, int hidden) {
  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim}).eps(1e-5)));
  fc1 = register_module("fc1", torch::nn::Linear(dim, hidden));
  fc2 = register_module("fc2", torch::nn::Linear(hidden, dim));
}

torch::Tensor MlpImpl::forward(const torch::Tensor& x) { return fc2->forward(Gelu(fc1->forward(norm->forward(x)))); }

TinyViTBlockImpl::TinyViTBlockImpl(int dim, int resolution, int heads, int window, double mlp_ratio)
    : dim(dim), resolution(resolution), window(window) {
  attn = register_module("attn", Attention(dim, dim / heads, heads, window));
  mlp = register_module("mlp", Mlp(dim, static_cast<int>(dim * mlp_ratio)));
  local_conv = register_module("local_conv", Conv2dBN(dim, dim, 3, 1, 1, dim));
}

torch::Tensor TinyViTBlockImpl::forward(const torch::Tensor& x) {
  const int64_t batch = x.size(0), tokens = x.size(1), r = resolution, ws = window;
  Require(tokens == r * r && x.size(2) == dim, "TinyViT block: expected tokens [B, ", r * r, ", ", dim, "]");
  torch::Tensor y;
  if (r == ws) {
    y = attn->forward(x);
  } else {
    const int64_t pad = (ws - r % ws) % ws, p = r + pad, nw = p / ws;
    y = x.reshape({batch, r, r, dim});
    if (pad > 0) y = torch::constant_pad_nd(y, {0, 0, 0, pad, 0, pad}, 0.0);  // before attn.norm, unmasked
    y = y.view({batch, nw, ws, nw, ws, dim}).transpose(2, 3).reshape({batch * nw * nw, ws * ws, dim});
    y = attn->forward(y);
    y = y.view({batch, nw, nw, ws, ws, dim}).transpose(2, 3).reshape({batch, p, p, dim});
    if (pad > 0) y = y.slice(1, 0, r).slice(2, 0, r);
    y = y.reshape({batch, tokens, dim});
  }
  torch::Tensor z = (x + y).transpose(1, 2).reshape({batch, dim, r, r});
  z = local_conv->forward(z).view({batch, dim, tokens}).transpose(1, 2);
  return z + mlp->forward(z);
}

BasicLayerImpl::BasicLayerImpl(int dim, int resolution, int depth, int heads, int window, double mlp_ratio,
                               int out_dim) {
  blocks = register_module("blocks", torch::nn::ModuleList());
  for (int i = 0; i < depth; ++i) blocks->push_back(TinyViTBlock(dim, resolution, heads, window, mlp_ratio));
  if (out_dim > 0) downsample = register_module("downsample", PatchMerging(resolution, dim, out_dim));
}

torch::Tensor BasicLayerImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = x;
  for (const auto& block : *blocks) y = block->as<TinyViTBlockImpl>()->forward(y);
  return downsample ? downsample->forward(y) : y;
}

LayerNorm2dImpl::LayerNorm2dImpl(int channels, double eps) : eps(eps) {
  weight = register_parameter("weight", torch::ones({channels}));
  bias = register_parameter("bias", torch::zeros({channels}));
}

torch::Tensor LayerNorm2dImpl::forward(const torch::Tensor& x) {
  const torch::Tensor u = x.mean(1, /*keepdim=*/true);
  const torch::Tensor s = (x - u).pow(2).mean(1, /*keepdim=*/true);
  const torch::Tensor y = (x - u) / torch::sqrt(s + eps);
  return weight.view({-1, 1, 1}) * y + bias.view({-1, 1, 1});
}

TinyViTImpl::TinyViTImpl() {
  const int dims[] = {64, 128, 160, 320}, depths[] = {2, 2, 6, 2}, heads[] = {2, 4, 5, 10},
            windows[] = {7, 7, 14, 7};
  const double mlp_ratio = 4.0, expand_ratio = 4.0;
  const int patches = kImageSize / 4;
  patch_embed = register_module("patch_embed", PatchEmbed(3, dims[0]));
  layers = register_module("layers", torch::nn::ModuleList());
  layers->push_back(ConvLayer(dims[0], patches, depths[0], dims[1], expand_ratio));
  for (int i = 1; i < 4; ++i) {
    const int resolution = patches >> (i == 3 ? 2 : i);  // the last PatchMerging keeps the grid
    layers->push_back(
        BasicLayer(dims[i], resolution, depths[i], heads[i], windows[i], mlp_ratio, i < 3 ? dims[i + 1] : 0));
  }
  neck = register_module(
      "neck", torch::nn::Sequential(torch::nn::Conv2d(torch::nn::Conv2dOptions(dims[3], kEmbedDim, 1).bias(false)),
                                    LayerNorm2d(kEmbedDim),
                                    torch::nn::Conv2d(torch::nn::Conv2dOptions(kEmbedDim, kEmbedDim, 3)
                                                          .padding(1)
                                                          .bias(false)),
                                    LayerNorm2d(kEmbedDim)));
}

torch::Tensor TinyViTImpl::forward(const torch::Tensor& x, std::vector<torch::Tensor>* stages) {
  Require(x.dim() == 4 && x.size(1) == 3 && x.size(2) == kImageSize && x.size(3) == kImageSize,
          "TinyViT: expected input [B, 3, ", kImageSize, ", ", kImageSize, "]");
  torch::Tensor y = patch_embed->forward(x);
  if (stages) stages->push_back(y);
  y = layers[0]->as<ConvLayerImpl>()->forward(y);
  if (stages) stages->push_back(y);
  for (size_t i = 1; i < layers->size(); ++i) {
    y = layers[i]->as<BasicLayerImpl>()->forward(y);
    if (stages) stages->push_back(y);
  }
  y = y.reshape({y.size(0), kEmbedSize, kEmbedSize, y.size(2)}).permute({0, 3, 1, 2});
  return neck->forward(y);
}

}  // namespace mapglue
