#include <torch/torch.h>

#include "mapglue/matcher/graphs.h"

#include <algorithm>
#include <cmath>

#include "mapglue/core/error.h"

namespace mapglue {

namespace F = torch::nn::functional;

std::vector<double> EpsSchedule(double eps0, int n_layers, double eps_min) {
  Require(n_layers > 0, "the matcher needs at least one layer");
  std::vector<double> eps(n_layers);
  const int half = n_layers / 2;
  for (int l = 0; l < n_layers; ++l) eps[l] = std::max(eps_min, l < half ? eps0 : eps0 * std::pow(0.5, l - half));
  return eps;
}

torch::Tensor LargestKeypointDistance(const torch::Tensor& keypoints, const torch::Tensor& valid) {
  torch::Tensor d = torch::cdist(keypoints, keypoints);  // [B, N, N]
  if (valid.defined()) d = d.masked_fill(~(valid.unsqueeze(2) & valid.unsqueeze(1)), 0);
  return std::get<0>(d.flatten(1).max(1));
}

torch::Tensor RadiusGraph(const torch::Tensor& keypoints, const torch::Tensor& eps) {
  const torch::Tensor d = torch::cdist(keypoints, keypoints);
  const int64_t n = keypoints.size(1);
  const torch::Tensor self = torch::eye(n, keypoints.options().dtype(torch::kBool)).unsqueeze(0);
  return (d <= eps.view({-1, 1, 1}).to(d.scalar_type())) | self;
}

namespace {
// Rows of `sim` [B, P, Q]: mark the top ceil(fraction * count) entries among the valid columns.
torch::Tensor TopFraction(const torch::Tensor& sim, double fraction, const torch::Tensor& valid_cols) {
  const int64_t b = sim.size(0), q = sim.size(2);
  if (!valid_cols.defined()) {
    // One k for all rows: the k-th largest value is the threshold (a selection, cheaper than topk).
    const int64_t k = std::max<int64_t>(1, static_cast<int64_t>(std::ceil(q * fraction)));
    const torch::Tensor kth = std::get<0>(sim.kthvalue(q - k + 1, -1, /*keepdim=*/true));
    return sim >= kth;
  }
  torch::Tensor s = sim;
  torch::Tensor counts = torch::full({b}, q, sim.options().dtype(torch::kInt64));
  if (valid_cols.defined()) {
    s = sim.masked_fill(~valid_cols.unsqueeze(1), -std::numeric_limits<float>::infinity());
    counts = valid_cols.sum(1);
  }
  // k per batch item; take the largest k over the batch, then drop ranks beyond each item's own k.
  const torch::Tensor k = torch::clamp_min(torch::ceil(counts.to(torch::kFloat64) * fraction), 1).to(torch::kInt64);
  const int64_t k_max = std::min<int64_t>(q, k.max().item<int64_t>());
  const torch::Tensor top = std::get<1>(s.topk(k_max, -1));  // [B, P, k_max], sorted
  const torch::Tensor rank_ok = torch::arange(k_max, k.options()).view({1, 1, -1}) < k.view({-1, 1, 1});
  torch::Tensor graph = torch::zeros(sim.sizes(), sim.options().dtype(torch::kBool));
  graph.scatter_(-1, top, rank_ok.expand({b, sim.size(1), k_max}));
  if (valid_cols.defined()) graph = graph & valid_cols.unsqueeze(1);
  return graph;
}
}  // namespace

std::pair<torch::Tensor, torch::Tensor> SemanticGraphs(const torch::Tensor& semantic0, const torch::Tensor& semantic1,
                                                       double fraction, const torch::Tensor& valid0,
                                                       const torch::Tensor& valid1) {
  Require(fraction > 0 && fraction <= 1, "semantic graph fraction must be in (0, 1], got ", fraction);
  const auto normalize = F::NormalizeFuncOptions().p(2).dim(-1).eps(1e-12);
  const torch::Tensor cos = torch::matmul(F::normalize(semantic0, normalize),
                                          F::normalize(semantic1, normalize).transpose(1, 2));  // [B, M, N]
  return {TopFraction(cos, fraction, valid1), TopFraction(cos.transpose(1, 2), fraction, valid0)};
}

}  // namespace mapglue
