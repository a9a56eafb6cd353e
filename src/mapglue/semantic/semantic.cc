#include <torch/torch.h>

#include "mapglue/semantic/semantic.h"

#include <filesystem>

#include "mapglue/core/error.h"
#include "mapglue/core/timer.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/semantic/preprocess.h"
#include "mapglue/semantic/tiny_vit.h"

namespace mapglue {

void SemanticOptions::Check() const {
  Require(!weights.empty(),
          "the semantic branch needs MobileSAM's image encoder weights (a safetensors file; see the README, "
          "\"Semantic descriptors (MobileSAM)\", to convert mobile_sam.pt)");
  Require(std::filesystem::is_regular_file(weights), "semantic weights file '", weights,
          "' does not exist (convert mobile_sam.pt as described in the README, \"Semantic descriptors (MobileSAM)\")");
}

cv::Point2d SemanticGridPoint(const SemanticEmbedding& e, const cv::Point2f& p) {
  const double stride = TinyViTImpl::kStride;
  return {(p.x + 0.5) * e.scale_x / stride - 0.5, (p.y + 0.5) * e.scale_y / stride - 0.5};
}

cv::Mat SampleSemantic(const SemanticEmbedding& e, const std::vector<cv::Point2f>& keypoints) {
  Require(!e.empty() && e.dense.shape.size() == 3, "semantic embedding is empty or not [C, h, w]");
  Require(e.scale_x > 0 && e.scale_y > 0, "semantic embedding has no resize scale");
  const int64_t channels = e.dense.shape[0], h = e.dense.shape[1], w = e.dense.shape[2];
  if (keypoints.empty()) return cv::Mat(0, static_cast<int>(channels), CV_32F);
  torch::NoGradGuard no_grad;
  const torch::Tensor dense = ToTorch(e.dense).to(torch::kFloat32).unsqueeze(0);
  // align_corners = false: normalised g = (cell + 0.5) / size * 2 - 1.
  torch::Tensor grid = torch::empty({1, 1, static_cast<int64_t>(keypoints.size()), 2}, torch::kFloat32);
  auto g = grid.accessor<float, 4>();
  for (size_t i = 0; i < keypoints.size(); ++i) {
    const cv::Point2d c = SemanticGridPoint(e, keypoints[i]);
    g[0][0][i][0] = static_cast<float>((c.x + 0.5) / w * 2.0 - 1.0);
    g[0][0][i][1] = static_cast<float>((c.y + 0.5) / h * 2.0 - 1.0);
  }
  namespace F = torch::nn::functional;
  const torch::Tensor sampled = F::grid_sample(dense, grid,
                                               F::GridSampleFuncOptions()
                                                   .mode(torch::kBilinear)
                                                   .padding_mode(torch::kBorder)
                                                   .align_corners(false));  // [1, C, 1, N]
  const torch::Tensor d = sampled[0].squeeze(1).t();                         // [N, C]
  return TensorToMat(F::normalize(d, F::NormalizeFuncOptions().p(2).dim(1)));
}

struct SemanticEncoder::Impl {
  SemanticOptions options;
  TinyViT net;
  torch::Device device{torch::kCPU};
  double seconds = 0;
};

SemanticEncoder::SemanticEncoder(const SemanticOptions& options) : impl_(std::make_unique<Impl>()) {
  options.Check();
  impl_->options = options;
  impl_->device = ParseDevice(options.device);
  LoadStateDict(*impl_->net, ReadSafetensors(options.weights), options.prefix, TinyViTUnusedTensors());
  impl_->net->eval();
  impl_->net->to(impl_->device);
}

SemanticEncoder::~SemanticEncoder() = default;

const std::string& SemanticEncoder::weights() const { return impl_->options.weights; }

double SemanticEncoder::last_seconds() const { return impl_->seconds; }

SemanticEmbedding SemanticEncoder::Embed(const Image& image) {
  Require(!image.rgb.empty() && image.rgb.type() == CV_8UC3, "semantic encoder: empty or non-RGB image ",
          image.source);
  torch::NoGradGuard no_grad;
  Stopwatch watch;
  cv::Size resized;
  const torch::Tensor x = SamPreprocess(image.rgb, TinyViTImpl::kImageSize, &resized).to(impl_->device);
  SemanticEmbedding e;
  e.dense = FromTorch(impl_->net->forward(x)[0]);
  e.image_size = image.size();
  e.scale_x = static_cast<double>(resized.width) / image.width();
  e.scale_y = static_cast<double>(resized.height) / image.height();
  impl_->seconds = watch.seconds();
  return e;
}

SemanticEmbedding SemanticEncoder::Describe(const Image& image, Features* features) {
  SemanticEmbedding e = Embed(image);
  if (features) {
    Require(features->image_size.empty() || features->image_size == image.size(),
            "semantic encoder: features were extracted from a ", features->image_size.width, "x",
            features->image_size.height, " image, not this ", image.width(), "x", image.height(), " one");
    features->semantic = SampleSemantic(e, features->keypoints);
  }
  return e;
}

}  // namespace mapglue
