#include <torch/torch.h>

#include "mapglue/features/superpoint_extractor.h"

#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/runtime.h"
#include "mapglue/core/timer.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/features/signal_mask.h"
#include "mapglue/features/superpoint.h"

namespace mapglue {

void SuperPointOptions::Check() const {
  keypoints.Check();
  Require(max_keypoints > 0, "max keypoints must be > 0, got ", max_keypoints);
  Require(max_side >= 0, "max side must be >= 0, got ", max_side);
  Require(fine_temperature > 0, "fine temperature must be > 0, got ", fine_temperature);
  Require(precision == "auto" || precision == "fp32" || precision == "bf16",
          "SuperPoint precision must be auto, fp32 or bf16, got '", precision, "'");
}

struct SuperPointExtractor::Impl {
  SuperPointOptions options;
  SuperPointNet net;
  FineNet fine{nullptr};  // null without options.fine_prefix
  torch::Device device{torch::kCPU};
  bool bf16 = false;  // the CNN under CPU autocast, its weights channels-last
};

namespace {
const std::string& RequireWeights(const SuperPointOptions& options) {
  Require(!options.weights.empty(), "SuperPoint/SES needs a weights file (the weights option: a .safetensors file)");
  return options.weights;
}
}  // namespace

SuperPointExtractor::SuperPointExtractor(const SuperPointOptions& options)
    : SuperPointExtractor(options, ReadSafetensors(RequireWeights(options))) {}

SuperPointExtractor::SuperPointExtractor(const SuperPointOptions& options, const SafeTensors& file)
    : impl_(std::make_unique<Impl>()) {
  options.Check();
  impl_->options = options;
  impl_->device = ParseDevice(options.device);
  LoadStateDict(*impl_->net, file, options.prefix);
  impl_->net->eval();
  impl_->net->to(impl_->device);
  if (!options.fine_prefix.empty()) {
    impl_->fine = FineNet(options.fine_centred);
    LoadStateDict(*impl_->fine, file, options.fine_prefix);
    impl_->fine->eval();
    impl_->fine->to(impl_->device);
  }
  impl_->bf16 = impl_->device.is_cpu() && UsesBFloat16(options.precision, true);
  if (impl_->bf16) ToChannelsLast(*impl_->net);
  if (impl_->bf16 && impl_->fine) ToChannelsLast(*impl_->fine);
}

SuperPointExtractor::~SuperPointExtractor() = default;

std::string SuperPointExtractor::Name() const {
  return impl_->options.keypoints.ses ? "ses" : "superpoint";
}

Features SuperPointExtractor::Extract(const Image& image) { return Extract(image, nullptr); }

Features SuperPointExtractor::Extract(const Image& image, DenseMaps* dense) {
  Require(!image.rgb.empty(), Name(), ": empty image ", image.source);
  const SuperPointOptions& o = impl_->options;
  torch::NoGradGuard no_grad;
  times_ = {};
  Stopwatch watch;

  cv::Mat rgb = image.rgb;
  double sx = 1, sy = 1;
  if (o.max_side > 0 && std::max(rgb.cols, rgb.rows) > o.max_side) {
    const double s = static_cast<double>(o.max_side) / std::max(rgb.cols, rgb.rows);
    cv::resize(image.rgb, rgb, cv::Size(), s, s, cv::INTER_AREA);
    sx = static_cast<double>(rgb.cols) / image.width();
    sy = static_cast<double>(rgb.rows) / image.height();
  }
  Require(rgb.cols >= 8 && rgb.rows >= 8, Name(), ": image ", image.source, " is smaller than 8x8 px");
  const torch::Tensor gray = RgbToGray(RgbToTensor(rgb)).to(impl_->device);
  torch::Tensor logits, raw, fine;
  {
    // Only the convolutions in bf16; the softmax and the normalisation run in fp32 below.
    CpuAutocast autocast(impl_->bf16);
    const torch::Tensor input = impl_->bf16 ? gray.contiguous(torch::MemoryFormat::ChannelsLast) : gray;
    // All four levels only for the fine head; Encode holds one at a time.
    const std::vector<torch::Tensor> levels =
        impl_->fine ? impl_->net->EncodePyramid(input) : std::vector<torch::Tensor>{impl_->net->Encode(input)};
    const torch::Tensor& x = levels.back();
    logits = impl_->net->DetectorLogits(x).to(torch::kFloat32).contiguous();
    raw = impl_->net->RawDescriptors(x).to(torch::kFloat32).contiguous();
    if (impl_->fine) fine = impl_->fine->forward(levels).to(torch::kFloat32)[0].to(torch::kCPU);
  }
  const torch::Tensor scores = CellScores(logits)[0].to(torch::kCPU);
  const torch::Tensor descriptors = NormalizeDescriptors(raw).to(torch::kCPU);
  times_.cnn = watch.seconds();

  watch.reset();
  // Keypoints only where the network's input has signal (SignalMask, in its pixels): the mask
  // goes into the selection, so the top max_keypoints are taken among those.
  Image seen = image;
  seen.rgb = rgb;
  if (!image.valid.empty() && rgb.size() != image.size())
    cv::resize(image.valid, seen.valid, rgb.size(), 0, 0, cv::INTER_NEAREST_EXACT);
  const cv::Mat signal = SignalMask(seen).clone();  // continuous, as from_blob reads it
  const torch::Tensor allowed = torch::from_blob(signal.data, {signal.rows, signal.cols}, torch::kUInt8).clone();
  const SelectedKeypoints selected = DetectKeypoints(scores, gray[0][0], o.keypoints, o.keypoints.detection_threshold,
                                                     o.max_keypoints, allowed);
  const torch::Tensor& keypoints = selected.keypoints;
  const torch::Tensor& values = selected.scores;
  const torch::Tensor& saliency = selected.saliency;
  const torch::Tensor sampled = SampleDescriptors(keypoints, descriptors);
  times_.saliency = selected.saliency_seconds;
  times_.select = watch.seconds() - selected.saliency_seconds;

  Features f;
  f.image_size = image.size();
  f.descriptors = TensorToMat(sampled);
  const auto kp = keypoints.accessor<float, 2>();
  const auto sc = values.accessor<float, 1>();
  for (int64_t i = 0; i < keypoints.size(0); ++i) {
    // Network pixels back to image pixels (pixel-centre convention of the resize).
    f.keypoints.emplace_back(static_cast<float>((kp[i][0] + 0.5) / sx - 0.5),
                             static_cast<float>((kp[i][1] + 0.5) / sy - 0.5));
    f.scores.push_back(sc[i]);
  }
  // The cell descriptors as rows, for the sub-cell refinement of matches (RefineMatchPoints).
  f.cells = cv::Size(static_cast<int>(descriptors.size(3)), static_cast<int>(descriptors.size(2)));
  f.dense = TensorToMat(descriptors[0].flatten(1).t().contiguous());
  f.dense_scale = cv::Point2d(sx, sy);
  if (fine.defined()) {
    f.fine_size = cv::Size(static_cast<int>(fine.size(2)), static_cast<int>(fine.size(1)));
    f.fine_temperature = o.fine_temperature;
    f.fine = TensorToMat(fine.reshape({fine.size(0), -1}).contiguous());
  }
  if (dense) {
    dense->scores = FromTorch(scores);
    dense->descriptors = FromTorch(descriptors[0]);
    dense->saliency = saliency.defined() ? FromTorch(saliency) : TensorData{};
    dense->scale_x = sx, dense->scale_y = sy;
  }
  return f;
}

}  // namespace mapglue
