#include "mapglue/train/alike.h"

#include <torch/torch.h>

#include <filesystem>

#include "mapglue/core/error.h"
#include "mapglue/core/torch_checkpoint.h"
#include "mapglue/core/torch_util.h"

namespace mapglue {

namespace F = torch::nn::functional;

namespace {

const AlikeConfig kConfigs[] = {
    {"alike-t", 8, 16, 32, 64, 64, true},
    {"alike-s", 8, 16, 48, 96, 96, true},
    {"alike-n", 16, 32, 64, 128, 128, true},
    {"alike-l", 32, 64, 128, 128, 128, false},
};

torch::Tensor Gate(const torch::Tensor& x) {
  return torch::relu(x);
}

torch::nn::Conv2d Conv(int in, int out, int k, bool bias) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, k).padding(k / 2).bias(bias));
}

// The size of dimension `dim` of tensor `name`, or -1 when absent or of lower rank.
int64_t DimOf(const SafeTensors& file, const std::string& name, size_t dim) {
  if (!file.contains(name)) return -1;
  const auto& shape = file.at(name).shape;
  return dim < shape.size() ? shape[dim] : -1;
}

}  // namespace

AlikeConfig AlikeConfig::Named(const std::string& name) {
  const std::string full = name.rfind("alike-", 0) == 0 ? name : "alike-" + name;
  for (const AlikeConfig& c : kConfigs)
    if (c.name == full) return c;
  Fail("unknown ALIKE configuration '", name, "' (expected alike-t, alike-s, alike-n or alike-l)");
}

AlikeConfig AlikeConfig::Infer(const SafeTensors& file) {
  const int64_t c1 = DimOf(file, "block1.conv1.weight", 0), c2 = DimOf(file, "block2.conv1.weight", 0),
                c3 = DimOf(file, "block3.conv1.weight", 0), c4 = DimOf(file, "block4.conv1.weight", 0),
                dim = DimOf(file, "convhead2.weight", 1);
  const bool single_head = !file.contains("convhead1.weight");
  for (const AlikeConfig& c : kConfigs)
    if (c.c1 == c1 && c.c2 == c2 && c.c3 == c3 && c.c4 == c4 && c.dim == dim && c.single_head == single_head) return c;
  Fail(file.source, ": not an ALIKE checkpoint of a published configuration (block channels ", c1, "/", c2, "/", c3,
       "/", c4, ", head width ", dim, single_head ? ", one head conv" : ", two head convs", "; -1 = tensor absent)");
}

AlikeConvBlockImpl::AlikeConvBlockImpl(int in, int out) {
  conv1 = register_module("conv1", Conv(in, out, 3, false));
  bn1 = register_module("bn1", torch::nn::BatchNorm2d(out));
  conv2 = register_module("conv2", Conv(out, out, 3, false));
  bn2 = register_module("bn2", torch::nn::BatchNorm2d(out));
}

torch::Tensor AlikeConvBlockImpl::forward(const torch::Tensor& x) {
  return Gate(bn2(conv2(Gate(bn1(conv1(x))))));
}

AlikeResBlockImpl::AlikeResBlockImpl(int in, int out) {
  conv1 = register_module("conv1", Conv(in, out, 3, false));
  bn1 = register_module("bn1", torch::nn::BatchNorm2d(out));
  conv2 = register_module("conv2", Conv(out, out, 3, false));
  bn2 = register_module("bn2", torch::nn::BatchNorm2d(out));
  downsample = register_module("downsample", Conv(in, out, 1, true));
}

torch::Tensor AlikeResBlockImpl::forward(const torch::Tensor& x) {
  return Gate(bn2(conv2(Gate(bn1(conv1(x))))) + downsample(x));
}

ALNetImpl::ALNetImpl(const AlikeConfig& config) : config_(config) {
  const AlikeConfig& c = config;
  Require(c.dim % 4 == 0 && c.c4 == c.dim, "ALNet: dim must be a multiple of 4 and equal c4");
  block1 = register_module("block1", AlikeConvBlock(3, c.c1));
  block2 = register_module("block2", AlikeResBlock(c.c1, c.c2));
  block3 = register_module("block3", AlikeResBlock(c.c2, c.c3));
  block4 = register_module("block4", AlikeResBlock(c.c3, c.c4));
  conv1 = register_module("conv1", Conv(c.c1, c.dim / 4, 1, false));
  conv2 = register_module("conv2", Conv(c.c2, c.dim / 4, 1, false));
  conv3 = register_module("conv3", Conv(c.c3, c.dim / 4, 1, false));
  conv4 = register_module("conv4", Conv(c.c4, c.dim / 4, 1, false));
  if (!c.single_head) convhead1 = register_module("convhead1", Conv(c.dim, c.dim, 1, false));
  convhead2 = register_module("convhead2", Conv(c.dim, c.dim + 1, 1, false));
}

std::pair<torch::Tensor, torch::Tensor> ALNetImpl::forward(const torch::Tensor& image) {
  Require(image.dim() == 4 && image.size(1) == 3, "ALNet: expected a [B, 3, H, W] image");
  const int64_t h = image.size(2), w = image.size(3);
  const int64_t hp = (h + 31) / 32 * 32, wp = (w + 31) / 32 * 32;
  const torch::Tensor x = (hp != h || wp != w) ? F::pad(image, F::PadFuncOptions({0, wp - w, 0, hp - h})) : image;
  auto pool = [](const torch::Tensor& t, int k) { return F::max_pool2d(t, F::MaxPool2dFuncOptions(k).stride(k)); };
  auto up = [&](const torch::Tensor& t) {
    return F::interpolate(
        t, F::InterpolateFuncOptions().size(std::vector<int64_t>{hp, wp}).mode(torch::kBilinear).align_corners(true));
  };
  const torch::Tensor x1 = block1(x);
  const torch::Tensor x2 = block2(pool(x1, 2));
  const torch::Tensor x3 = block3(pool(x2, 4));
  const torch::Tensor x4 = block4(pool(x3, 4));
  torch::Tensor f = torch::cat({Gate(conv1(x1)), up(Gate(conv2(x2))), up(Gate(conv3(x3))), up(Gate(conv4(x4)))}, 1);
  if (convhead1) f = Gate(convhead1(f));
  const torch::Tensor out = convhead2(f).slice(2, 0, h).slice(3, 0, w);
  const int64_t dim = config_.dim;
  const torch::Tensor scores = torch::sigmoid(out.select(1, dim));
  const torch::Tensor descriptors =
      F::normalize(out.slice(1, 0, dim), F::NormalizeFuncOptions().p(2).dim(1).eps(1e-12));
  return {scores, descriptors};
}

ALNet LoadAlike(const SafeTensors& file, const std::string& kind) {
  const AlikeConfig config = kind.empty() ? AlikeConfig::Infer(file) : AlikeConfig::Named(kind);
  ALNet net(config);
  LoadStateDict(*net, file);
  net->eval();
  return net;
}

ALNet LoadAlike(const std::string& path, const std::string& kind) {
  const std::string ext = std::filesystem::path(path).extension().string();
  return LoadAlike(ext == ".safetensors" ? ReadSafetensors(path) : ReadTorchCheckpoint(path), kind);
}

}  // namespace mapglue
