#include "mapglue/train/backbone.h"

#include <tuple>

#include "mapglue/core/torch_util.h"
#include "mapglue/train/loss.h"

namespace F = torch::nn::functional;

namespace mapglue {

BackboneOutput RunBackbone(SuperPointNetImpl& net, const torch::Tensor& image, bool bf16, FineNetImpl* fine) {
  CpuAutocast autocast(bf16);
  const std::vector<torch::Tensor> levels =
      fine ? net.EncodePyramid(image) : std::vector<torch::Tensor>{net.Encode(image)};
  const torch::Tensor& x = levels.back();
  BackboneOutput d;
  d.logits = net.DetectorLogits(x).to(torch::kFloat32);
  {
    torch::NoGradGuard no_grad;
    d.scores = CellScores(d.logits);
  }
  d.descriptors = NormalizeDescriptors(net.RawDescriptors(x).to(torch::kFloat32));
  if (fine) d.fine = fine->forward(levels).to(torch::kFloat32);
  return d;
}

torch::Tensor CellPositions(const torch::Tensor& logits) {
  // CellScores with the dustbin's logit at -1e9: its softmax weight is 0, the 64 pixels share 1.
  return CellScores(torch::cat({logits.slice(1, 0, 64), torch::full_like(logits.slice(1, 64, 65), -1e9)}, 1));
}

void ResetDetectorPositions(SuperPointNetImpl& net) {
  torch::NoGradGuard no_grad;
  torch::Tensor w = net.convPb->weight, b = net.convPb->bias;
  const int64_t k = b.slice(0, 0, 64).argmax().item<int64_t>();
  const torch::Tensor row = w[k].clone();
  w.slice(0, 0, 64).copy_(row.unsqueeze(0).expand_as(w.slice(0, 0, 64)));
  w.slice(0, 0, 64).add_(torch::randn_like(w.slice(0, 0, 64)) * (0.01 * row.std().item<double>()));
  b.slice(0, 0, 64).fill_(b[k].item<double>());
}

ViewKeypoints TrainingKeypoints(const BackboneOutput& backbone, const torch::Tensor& image,
                                const KeypointConfig& config, int max_keypoints) {
  const int64_t views = image.size(0);
  ViewKeypoints out;
  for (int64_t k = 0; k < views; ++k) {
    {
      torch::NoGradGuard no_grad;
      out.keypoints.push_back(DetectKeypoints(backbone.scores[k], image[k][0], config, 0.0, max_keypoints).keypoints);
    }
    out.descriptors.push_back(SampleDescriptors(out.keypoints.back(), backbone.descriptors.slice(0, k, k + 1)));
  }
  return out;
}

torch::Tensor AtCellPixels(const torch::Tensor& map) {
  const int64_t b = map.size(0), h = map.size(2) / 8, w = map.size(3) / 8;
  const torch::Tensor px = CellPixels(h, w).to(map.device());
  // align_corners: -1 and 1 are the centres of the first and last pixel.
  const torch::Tensor scale = torch::tensor({2.0 / (map.size(3) - 1), 2.0 / (map.size(2) - 1)}, px.options());
  const torch::Tensor grid = (px * scale - 1).to(map.scalar_type()).view({1, h, w, 2}).expand({b, h, w, 2});
  const torch::Tensor out =
      F::grid_sample(map, grid, F::GridSampleFuncOptions().mode(torch::kBilinear).align_corners(true));
  return F::normalize(out, F::NormalizeFuncOptions().p(2).dim(1).eps(1e-12));
}

TeacherTargets RunTeacher(ALNetImpl& teacher, const torch::Tensor& image, bool bf16) {
  torch::NoGradGuard no_grad;
  torch::Tensor scores, descriptors;
  {
    CpuAutocast autocast(bf16);
    std::tie(scores, descriptors) = teacher.forward(image.expand({-1, 3, -1, -1}));
  }
  TeacherTargets t;
  t.cells = AtCellPixels(descriptors.to(torch::kFloat32));
  t.scores = scores.to(torch::kFloat32);
  return t;
}

}  // namespace mapglue
