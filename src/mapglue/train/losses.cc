#include "mapglue/train/losses.h"

#include "mapglue/core/error.h"
#include "mapglue/matcher/transformer.h"
#include "mapglue/train/ground_truth.h"

namespace F = torch::nn::functional;

namespace mapglue {

namespace {

// At most `max_rows` rows of [N, ...] tensors, evenly spaced (the same rows of each).
torch::Tensor EvenRows(int64_t n, int64_t max_rows, const torch::Device& device) {
  const auto opts = torch::TensorOptions().device(device);
  if (n <= max_rows) return torch::arange(n, opts.dtype(torch::kLong));
  return torch::linspace(0, static_cast<double>(n - 1), max_rows, opts.dtype(torch::kFloat64)).round().to(torch::kLong);
}

// The logits of the cells holding pixels px ([n, 2] int64 (x, y)): [n, 65].
torch::Tensor CellRows(const torch::Tensor& logits, const torch::Tensor& px) {
  const torch::Tensor x = px.select(1, 0), y = px.select(1, 1);
  return logits.index({torch::indexing::Slice(), torch::div(y, 8, "floor"), torch::div(x, 8, "floor")}).t();
}

}  // namespace

torch::Tensor MatcherLoss(const std::vector<torch::Tensor>& layer_log_p, int64_t i, int64_t m, int64_t n,
                          const torch::Tensor& positives, const torch::Tensor& negative, const LossOptions& options,
                          LossTerms* last) {
  torch::Tensor sum = torch::zeros({}, positives.options().dtype(torch::kFloat32));
  for (size_t l = 0; l < layer_log_p.size(); ++l) {
    const torch::Tensor lp = layer_log_p[l][i].slice(0, 0, m).slice(1, 0, n);
    LossTerms t = MatchingLoss(lp, positives, negative, options);
    sum = sum + t.total;
    if (l + 1 == layer_log_p.size()) *last = std::move(t);
  }
  return sum;
}

torch::Tensor ConfidenceLoss(const std::vector<torch::Tensor>& layer_log_p, const std::vector<torch::Tensor>& confidence0,
                             const std::vector<torch::Tensor>& confidence1, int64_t i, int64_t m, int64_t n,
                             double threshold) {
  Require(!layer_log_p.empty() && confidence0.size() + 1 == layer_log_p.size() &&
              confidence1.size() == confidence0.size(),
          "train: the confidence loss needs every layer's log P and the confidences of all layers but the last");
  auto predict = [&](const torch::Tensor& log_p) {
    return FilterMatches(log_p[i].slice(0, 0, m).slice(1, 0, n).unsqueeze(0).detach(), threshold);
  };
  const MutualMatches last = predict(layer_log_p.back());
  torch::Tensor sum = torch::zeros({}, layer_log_p.back().options().dtype(torch::kFloat32));
  if (m == 0 || n == 0) return sum;
  for (size_t l = 0; l + 1 < layer_log_p.size(); ++l) {
    const MutualMatches now = predict(layer_log_p[l]);
    const torch::Tensor same = torch::cat({now.matches0[0] == last.matches0[0], now.matches1[0] == last.matches1[0]});
    const torch::Tensor confidence =
        torch::cat({confidence0[l][i].slice(0, 0, m), confidence1[l][i].slice(0, 0, n)}).to(torch::kFloat32);
    sum = sum + torch::binary_cross_entropy(confidence, same.to(torch::kFloat32));
  }
  return sum;
}

LossTerms DescriptorLoss(const torch::Tensor& d0, const torch::Tensor& d1, double temperature,
                         const torch::Tensor& positives, const torch::Tensor& negative, const LossOptions& options) {
  const torch::Tensor sim = torch::matmul(d0, d1.t()) / temperature;
  return MatchingLoss(torch::log_softmax(sim, 0) + torch::log_softmax(sim, 1), positives, negative, options);
}

torch::Tensor TeacherDescriptorLoss(const torch::Tensor& student0, const torch::Tensor& student1,
                                    const torch::Tensor& teacher0, const torch::Tensor& teacher1, int64_t max_cells,
                                    double temperature) {
  auto rows = [](const torch::Tensor& a, const torch::Tensor& b) {
    return torch::cat({a.flatten(1), b.flatten(1)}, 1).t();  // [2 h w, D]
  };
  const torch::Tensor student = rows(student0, student1), teacher = rows(teacher0, teacher1);
  const torch::Tensor keep = EvenRows(student.size(0), max_cells, student.device());
  return SimilarityDistillationLoss(student.index_select(0, keep), teacher.index_select(0, keep), temperature);
}

torch::Tensor TeacherDetectorLoss(const torch::Tensor& logits, const torch::Tensor& labels) {
  // The mean over each view's cells that are not ignored (all of them for per-view labels).
  const torch::Tensor per_cell = F::cross_entropy(
      logits, labels, F::CrossEntropyFuncOptions().reduction(torch::kNone).ignore_index(kIgnoredCell));
  const torch::Tensor counted = (labels != kIgnoredCell).sum({1, 2}).clamp_min(1).to(per_cell.dtype());
  return (per_cell.sum({1, 2}) / counted).sum() / 2;
}

torch::Tensor ProjectedInside(const torch::Tensor& keypoints, const Homography& h, int64_t width, int64_t height,
                              const torch::Device& device) {
  const torch::Tensor q = ProjectPoints(keypoints.cpu(), h).round();
  const torch::Tensor inside = (q.select(1, 0) >= 0) & (q.select(1, 0) <= (width / 8) * 8 - 1) & (q.select(1, 1) >= 0) &
                               (q.select(1, 1) <= (height / 8) * 8 - 1);
  return q.index_select(0, inside.nonzero().squeeze(1)).to(device);
}

void DetectorLoss::Add(const torch::Tensor& logits, const torch::Tensor& targets, const torch::Tensor& keypoints,
                       const torch::Tensor& dustbin) {
  const torch::Tensor t = targets.round().to(torch::kLong);
  logits_[0].push_back(CellRows(logits, t));
  targets_[0].push_back((t.select(1, 1) % 8) * 8 + (t.select(1, 0) % 8));
  const torch::Tensor neg = keypoints.to(torch::kLong).index_select(0, dustbin.nonzero().squeeze(1));
  logits_[1].push_back(CellRows(logits, neg));
  targets_[1].push_back(torch::full({neg.size(0)}, 64, neg.options()));
}

torch::Tensor DetectorLoss::Loss(const torch::TensorOptions& options) const {
  torch::Tensor loss = torch::zeros({}, options);
  for (int side = 0; side < 2; ++side) {
    const torch::Tensor logits = torch::cat(logits_[side], 0);
    if (logits.size(0) > 0) loss = loss + 0.5 * F::cross_entropy(logits, torch::cat(targets_[side], 0));
  }
  return loss;
}

}  // namespace mapglue
