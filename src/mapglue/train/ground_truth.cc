#include "mapglue/train/ground_truth.h"

#include <torch/torch.h>

#include <limits>

#include "mapglue/core/error.h"

namespace mapglue {

void GroundTruthOptions::Check() const {
  Require(positive_threshold > 0, "ground truth: positive threshold must be > 0, got ", positive_threshold);
  Require(negative_threshold >= positive_threshold, "ground truth: negative threshold (", negative_threshold,
          ") must be >= the positive threshold (", positive_threshold, ")");
}

torch::Tensor ProjectPoints(const torch::Tensor& points, const Homography& h) {
  const torch::Tensor p = points.to(torch::kFloat64);
  const torch::Tensor m =
      torch::tensor({h(0, 0), h(0, 1), h(0, 2), h(1, 0), h(1, 1), h(1, 2), h(2, 0), h(2, 1), h(2, 2)}, p.options())
          .view({3, 3});
  const torch::Tensor ph = torch::cat({p, torch::ones({p.size(0), 1}, p.options())}, 1);  // [N, 3]
  const torch::Tensor q = torch::matmul(ph, m.t());
  const torch::Tensor w = q.select(1, 2).unsqueeze(1);
  const torch::Tensor xy = q.slice(1, 0, 2) / w;
  const torch::Tensor bad = (w <= 1e-12).expand_as(xy);
  return torch::where(bad, torch::full_like(xy, std::numeric_limits<double>::infinity()), xy).to(points.scalar_type());
}

namespace {
// [M, 2], [N, 2] -> [M, N] Euclidean distances (inf where a point is inf).
torch::Tensor Distances(const torch::Tensor& a, const torch::Tensor& b) {
  const torch::Tensor d = a.unsqueeze(1) - b.unsqueeze(0);
  torch::Tensor dist = (d * d).sum(-1).sqrt();
  return torch::nan_to_num(dist, std::numeric_limits<double>::infinity());
}

torch::Tensor Inside(const torch::Tensor& p, const cv::Size& size) {
  const torch::Tensor x = p.select(1, 0), y = p.select(1, 1);
  return (x >= -0.5) & (y >= -0.5) & (x <= size.width - 0.5) & (y <= size.height - 0.5);
}
}  // namespace

GroundTruth ComputeGroundTruth(const torch::Tensor& kp0, const torch::Tensor& kp1, const Homography& h_1_from_0,
                               const cv::Size& size0, const cv::Size& size1, const GroundTruthOptions& options) {
  options.Check();
  Require(kp0.dim() == 2 && kp0.size(1) == 2 && kp1.dim() == 2 && kp1.size(1) == 2,
          "ground truth: keypoints must be [N, 2]");
  const int64_t m = kp0.size(0), n = kp1.size(0);
  const auto opts = kp0.options();
  GroundTruth gt;
  const torch::Tensor p01 = ProjectPoints(kp0, h_1_from_0);          // kp0 in image1
  const torch::Tensor p10 = ProjectPoints(kp1, Invert(h_1_from_0));  // kp1 in image0
  gt.covisible0 = Inside(p01, size1);
  gt.covisible1 = Inside(p10, size0);
  if (m == 0 || n == 0) {
    gt.positives = torch::zeros({0, 2}, opts.dtype(torch::kLong));
    gt.negative = torch::ones({m, n}, opts.dtype(torch::kBool));
    gt.unmatched0 = torch::ones({m}, opts.dtype(torch::kBool));
    gt.unmatched1 = torch::ones({n}, opts.dtype(torch::kBool));
    return gt;
  }
  const torch::Tensor d01 = Distances(p01, kp1);  // [M, N] in image1
  const torch::Tensor d10 = Distances(kp0, p10);  // [M, N] in image0
  const torch::Tensor nn01 = d01.argmin(1);       // [M] nearest j of each i
  const torch::Tensor nn10 = d10.argmin(0);       // [N] nearest i of each j
  const torch::Tensor rows = torch::arange(m, opts.dtype(torch::kLong));
  const torch::Tensor mutual = nn10.index_select(0, nn01) == rows;  // [M]
  const torch::Tensor close = (d01.gather(1, nn01.unsqueeze(1)).squeeze(1) < options.positive_threshold) &
                              (d10.gather(1, nn01.unsqueeze(1)).squeeze(1) < options.positive_threshold);
  const torch::Tensor keep = (mutual & close).nonzero().squeeze(1);
  gt.positives = torch::stack({keep, nn01.index_select(0, keep)}, 1);
  gt.negative = torch::minimum(d01, d10) > options.negative_threshold;
  gt.unmatched0 = gt.negative.all(1);
  gt.unmatched1 = gt.negative.all(0);
  return gt;
}

}  // namespace mapglue
