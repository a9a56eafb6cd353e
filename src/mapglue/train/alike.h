// The ALIKE network (ALNet; Zhao et al., "ALIKE: Accurate and Lightweight Keypoint Detection and
// Descriptor Extraction", IEEE TMM 2022) for its four published configurations, used as a frozen
// teacher to warm-start SuperPoint by distillation (train/trainer.h). Submodules carry the names
// of the reference implementation, so its checkpoints (alike-{t,s,n,l}.pth) load by name, strictly.
//
//   block1: conv3x3(3 -> c1) BN ReLU, conv3x3(c1 -> c1) BN ReLU          (full resolution)
//   max-pool 2, block2: ResNet basic block c1 -> c2 (1x1 conv with bias on the shortcut)  (1/2)
//   max-pool 4, block3: c2 -> c3                                                          (1/8)
//   max-pool 4, block4: c3 -> c4                                                          (1/32)
//   conv1..conv4: 1x1 (no bias) to dim/4 each, ReLU; upsampled bilinearly (align_corners) by
//   1, 2, 8, 32 to full resolution and concatenated (dim channels);
//   head: [convhead1 1x1 dim -> dim, ReLU (alike-l only)], convhead2 1x1 dim -> dim + 1 (no bias);
//   descriptors = the first dim channels L2-normalised, score map = sigmoid of the last.
// Every BN is used in inference mode (running statistics). The gate is ReLU: the published ALIKE
// code uses nn.ReLU (SELU is ALIKED's); the test suite checks that the shipped weights give
// repeatable matches under ReLU and not under SELU.
#pragma once

#include <torch/torch.h>

#include <string>
#include <utility>

#include "mapglue/core/safetensors.h"

namespace mapglue {

struct AlikeConfig {
  std::string name = "alike-n";  // alike-t, alike-s, alike-n, alike-l
  int c1 = 16, c2 = 32, c3 = 64, c4 = 128, dim = 128;
  bool single_head = true;  // false: convhead1 before convhead2 (alike-l)
  // "alike-t" (or "t"), ... An unknown name is an Error listing the four.
  static AlikeConfig Named(const std::string& name);
  // The published configuration whose tensor shapes `file` has (block1.conv1.weight, ...); an
  // Error naming the file when none fits.
  static AlikeConfig Infer(const SafeTensors& file);
};

class AlikeConvBlockImpl : public torch::nn::Module {
 public:
  AlikeConvBlockImpl(int in, int out);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr}, bn2{nullptr};
};
TORCH_MODULE(AlikeConvBlock);

class AlikeResBlockImpl : public torch::nn::Module {
 public:
  AlikeResBlockImpl(int in, int out);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, downsample{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr}, bn2{nullptr};
};
TORCH_MODULE(AlikeResBlock);

class ALNetImpl : public torch::nn::Module {
 public:
  explicit ALNetImpl(const AlikeConfig& config = {});

  // image: [B, 3, H, W] RGB in [0, 1] (for a gray image, the gray value in all three channels), any
  // size: zero-padded at the bottom and right to multiples of 32 as ALIKE does, outputs cropped back.
  // Returns scores [B, H, W] in (0, 1) and descriptors [B, dim, H, W], L2-normalised over channels.
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& image);

  const AlikeConfig& config() const { return config_; }

  AlikeConvBlock block1{nullptr};
  AlikeResBlock block2{nullptr}, block3{nullptr}, block4{nullptr};
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, conv3{nullptr}, conv4{nullptr}, convhead1{nullptr},
      convhead2{nullptr};

 private:
  AlikeConfig config_;
};
TORCH_MODULE(ALNet);

// An ALNet in eval mode with the weights of `path`: a PyTorch checkpoint (.pth, read by
// ReadTorchCheckpoint) or a safetensors file with the same tensor names. `kind` "" takes the
// configuration from the tensor shapes; otherwise it must fit them. Strict (LoadStateDict): a
// missing, unexpected or mis-shaped tensor is an Error naming it and the file.
ALNet LoadAlike(const std::string& path, const std::string& kind = "");
ALNet LoadAlike(const SafeTensors& file, const std::string& kind = "");

}  // namespace mapglue
