#include "mapglue/train/loss.h"

#include <torch/torch.h>

#include <cmath>

#include "mapglue/core/error.h"
#include "mapglue/features/superpoint.h"
#include "mapglue/train/ground_truth.h"

namespace F = torch::nn::functional;

namespace mapglue {

void LossOptions::Check() const {
  Require(match_threshold >= 0 && match_threshold < 1, "loss: match threshold must be in [0, 1), got ",
          match_threshold);
  Require(clamp > 0 && clamp < 0.5, "loss: clamp must be in (0, 0.5), got ", clamp);
}

torch::Tensor PredictedMatches(const torch::Tensor& log_p, double threshold) {
  torch::NoGradGuard no_grad;
  const int64_t m = log_p.size(0), n = log_p.size(1);
  torch::Tensor pred = torch::zeros({m, n}, log_p.options().dtype(torch::kBool));
  if (m == 0 || n == 0) return pred;
  const auto row = log_p.max(1);  // best j of each i
  const torch::Tensor j = std::get<1>(row), i_of_j = std::get<1>(log_p.max(0));
  const torch::Tensor i = torch::arange(m, j.options());
  const torch::Tensor keep = (i_of_j.index_select(0, j) == i) & (std::get<0>(row).exp() > threshold);
  const torch::Tensor ii = i.index({keep}), jj = j.index({keep});
  pred.index_put_({ii, jj}, true);
  return pred;
}

namespace {
// Mean of `values` or 0 (keeping the graph) when empty.
torch::Tensor MeanOrZero(const torch::Tensor& values, const torch::Tensor& like) {
  if (values.numel() == 0) return like.new_zeros({});
  return values.mean();
}
}  // namespace

LossTerms MatchingLoss(const torch::Tensor& log_p, const torch::Tensor& positives, const torch::Tensor& negative,
                       const LossOptions& options) {
  options.Check();
  Require(log_p.dim() == 2 && negative.sizes() == log_p.sizes(), "loss: log_p and negative must be [M, N] alike");
  Require(positives.dim() == 2 && positives.size(1) == 2, "loss: positives must be [P, 2]");
  // log p straight from the (stable) log dual softmax: clamping p would zero the gradient of the
  // positives, whose p starts near 1 / (M N); the floor only guards against -inf.
  const torch::Tensor log_p_c = log_p.clamp_min(std::log(options.clamp) * 8);
  const torch::Tensor log_1mp = torch::log1p(-log_p.exp().clamp_max(1 - options.clamp));
  const torch::Tensor pi = positives.select(1, 0), pj = positives.select(1, 1);

  const torch::Tensor pred = PredictedMatches(log_p.detach(), options.match_threshold);
  const torch::Tensor pos_pred = pred.index({pi, pj});  // [P]
  const torch::Tensor fp = pred & negative;

  LossTerms t;
  const torch::Tensor pos_log = log_p_c.index({pi, pj});
  t.pos = -MeanOrZero(pos_log, log_p);
  t.neg = -MeanOrZero(log_1mp.masked_select(negative), log_p);
  t.fp = -MeanOrZero(log_1mp.masked_select(fp), log_p);
  t.fn = -MeanOrZero(pos_log.masked_select(~pos_pred), log_p);
  t.n_pos = positives.size(0);
  t.n_neg = negative.sum().item<int64_t>();
  t.n_fp = fp.sum().item<int64_t>();
  t.n_fn = (~pos_pred).sum().item<int64_t>();
  t.total = t.pos + (t.neg + t.fp + t.fn) / 3.0;
  return t;
}

namespace {
// One direction of DenseDescriptorLoss: queries from `from` ([D, h, w], view of size_from) into `to`.
torch::Tensor DenseDirection(const torch::Tensor& from, const torch::Tensor& to, const cv::Matx33d& h_to_from,
                             const cv::Size& size_to, double temperature, double exclusion_px, int64_t* queries) {
  const int64_t dim = from.size(0), hf = from.size(1), wf = from.size(2), ht = to.size(1), wt = to.size(2);
  const torch::Tensor proj = ProjectPoints(CellPixels(hf, wf), h_to_from);  // in `to`; inf behind the camera
  const double margin = 4;
  const torch::Tensor x = proj.select(1, 0), y = proj.select(1, 1);
  const torch::Tensor inside =
      (x >= margin) & (x <= size_to.width - 1 - margin) & (y >= margin) & (y <= size_to.height - 1 - margin);
  const torch::Tensor idx = inside.nonzero().squeeze(1);
  *queries = idx.size(0);
  if (idx.size(0) == 0) return from.new_zeros({});
  const torch::Tensor p = proj.index_select(0, idx);
  const torch::Tensor query = from.reshape({dim, -1}).t().index_select(0, idx.to(from.device()));  // [q, D]
  const torch::Tensor positive =
      SampleDescriptors(p.to(from.options().dtype(torch::kFloat32)), to.unsqueeze(0));  // [q, D]
  const torch::Tensor cells = to.reshape({dim, -1});                                    // [D, m]
  // Cells of `to` near the projected point are not negatives (they see the same place).
  const torch::Tensor near = (torch::cdist(p, CellPixels(ht, wt)) <= exclusion_px).to(from.device());
  const torch::Tensor neg = (torch::matmul(query, cells) / temperature).masked_fill(near, -1e9);  // [q, m]
  const torch::Tensor pos = (query * positive).sum(1, true) / temperature;                        // [q, 1]
  return -torch::log_softmax(torch::cat({pos, neg}, 1), 1).select(1, 0).mean();
}
}  // namespace

torch::Tensor DenseDescriptorLoss(const torch::Tensor& d0, const torch::Tensor& d1, const cv::Matx33d& h_1_from_0,
                                  const cv::Size& size0, const cv::Size& size1, double temperature,
                                  double exclusion_px) {
  Require(d0.dim() == 3 && d1.dim() == 3 && d0.size(0) == d1.size(0), "dense loss: maps must be [D, h, w] alike");
  Require(temperature > 0, "dense loss: temperature must be > 0");
  int64_t n01 = 0, n10 = 0;
  const torch::Tensor a = DenseDirection(d0, d1, h_1_from_0, size1, temperature, exclusion_px, &n01);
  const torch::Tensor b = DenseDirection(d1, d0, Invert(h_1_from_0), size0, temperature, exclusion_px, &n10);
  if (n01 + n10 == 0) return d0.new_zeros({});
  return (a * static_cast<double>(n01) + b * static_cast<double>(n10)) / static_cast<double>(n01 + n10);
}

torch::Tensor SimilarityDistillationLoss(const torch::Tensor& student, const torch::Tensor& teacher,
                                         double temperature) {
  Require(student.dim() == 2 && teacher.dim() == 2 && student.size(0) == teacher.size(0),
          "distillation loss: student [N, D] and teacher [N, Dt] must have the same rows");
  Require(temperature > 0, "distillation loss: temperature must be > 0");
  const int64_t n = student.size(0);
  if (n < 2) return (student * 0).sum();  // 0, in the graph
  // The diagonal (self-similarity, always 1) is left out of both softmaxes: a large finite
  // negative logit rather than -inf keeps p log p finite (0 * finite) there.
  const torch::Tensor eye = torch::eye(n, student.options().dtype(torch::kBool));
  auto log_rows = [&](const torch::Tensor& d) {
    return torch::log_softmax((torch::matmul(d, d.t()) / temperature).masked_fill(eye, -1e4), 1);
  };
  const torch::Tensor log_p = log_rows(teacher.detach().to(student.dtype()));
  const torch::Tensor log_q = log_rows(student);
  return (log_p.exp() * (log_p - log_q)).sum(1).mean();
}

torch::Tensor CellLabels(const torch::Tensor& scores, int nms_radius, double threshold, int border) {
  Require(scores.dim() == 3, "CellLabels: expected [B, H, W] scores");
  torch::NoGradGuard no_grad;
  const int64_t b = scores.size(0), h = scores.size(1) / 8, w = scores.size(2) / 8;
  torch::Tensor s = SimpleNms(scores.slice(1, 0, h * 8).slice(2, 0, w * 8), nms_radius);
  if (border > 0) {
    torch::Tensor inside = torch::zeros_like(s, s.options().dtype(torch::kBool));
    inside.slice(1, border, h * 8 - border).slice(2, border, w * 8 - border).fill_(true);
    s = s * inside;
  }
  s = torch::where(s > threshold, s, torch::zeros_like(s));
  // [B, 8h, 8w] -> [B, h, w, 64] with channel dy * 8 + dx.
  const torch::Tensor cells = s.view({b, h, 8, w, 8}).permute({0, 1, 3, 2, 4}).reshape({b, h, w, 64});
  const auto best = cells.max(3);
  return torch::where(std::get<0>(best) > 0, std::get<1>(best), torch::full_like(std::get<1>(best), 64));
}

ViewWarp WarpGrid(const cv::Matx33d& h_other_from_own, int64_t own_h, int64_t own_w, int64_t other_h, int64_t other_w,
                  const torch::TensorOptions& options) {
  const torch::Tensor ys = torch::arange(own_h, torch::kFloat64), xs = torch::arange(own_w, torch::kFloat64);
  const std::vector<torch::Tensor> yx = torch::meshgrid({ys, xs}, "ij");
  const torch::Tensor px = torch::stack({yx[1].reshape(-1), yx[0].reshape(-1)}, 1);  // [H W, 2] as (x, y)
  const torch::Tensor q = ProjectPoints(px, h_other_from_own);
  const torch::Tensor qx = q.select(1, 0), qy = q.select(1, 1);
  ViewWarp w;
  w.inside = ((qx >= 0) & (qx <= other_w - 1) & (qy >= 0) & (qy <= other_h - 1))
                 .view({own_h, own_w})
                 .to(options.device());
  w.grid = torch::stack({qx * (2.0 / (other_w - 1)) - 1, qy * (2.0 / (other_h - 1)) - 1}, 1)
               .clamp(-2, 2)
               .to(options.device(), options.dtype().toScalarType())
               .view({1, own_h, own_w, 2});
  return w;
}

namespace {
// `map` [H', W'] sampled at the warp's grid: [H, W], 0 outside.
torch::Tensor Warped(const torch::Tensor& map, const ViewWarp& warp) {
  return F::grid_sample(map.view({1, 1, map.size(0), map.size(1)}), warp.grid,
                        F::GridSampleFuncOptions().mode(torch::kBilinear).align_corners(true).padding_mode(torch::kZeros))
      .view({warp.grid.size(1), warp.grid.size(2)});
}

// 1 - the mean windowed cosine similarity of `own` and `other_here` (both [H, W]) over the windows
// wholly inside (`inside`); 0 with no such window.
torch::Tensor PatchCosineLoss(const torch::Tensor& own, const torch::Tensor& other_here, const torch::Tensor& inside,
                              int patch) {
  const auto pool = [&](const torch::Tensor& x) {
    return F::avg_pool2d(x.unsqueeze(0).unsqueeze(0), F::AvgPool2dFuncOptions(patch).stride(patch / 2)).view(-1);
  };
  const torch::Tensor m = inside.to(own.dtype()), a = own * m, b = other_here * m;
  const torch::Tensor keep = pool(m) > 0.999;
  if (!keep.any().item<bool>()) return own.sum() * 0;
  const torch::Tensor cosine = pool(a * b) / (pool(a * a) * pool(b * b) + 1e-20).sqrt();
  return 1 - cosine.index({keep}).mean();
}

// 1 - the mean over (patch + 1)^2 windows of (max - mean) of `heat` [H, W].
torch::Tensor PeakinessLoss(const torch::Tensor& heat, int patch) {
  const torch::Tensor x = heat.unsqueeze(0).unsqueeze(0);
  const int k = patch + 1, pad = patch / 2;
  const torch::Tensor peak = F::max_pool2d(x, F::MaxPool2dFuncOptions(k).stride(1).padding(pad));
  const torch::Tensor mean = F::avg_pool2d(x, F::AvgPool2dFuncOptions(k).stride(1).padding(pad).count_include_pad(false));
  return 1 - (peak - mean).mean();
}
}  // namespace

torch::Tensor RepeatabilityLoss(const torch::Tensor& heat0, const torch::Tensor& heat1, const cv::Matx33d& h_1_from_0,
                                int patch) {
  Require(heat0.dim() == 2 && heat1.dim() == 2, "RepeatabilityLoss: expected [H, W] heatmaps");
  Require(patch >= 2 && patch % 2 == 0, "RepeatabilityLoss: patch must be even and >= 2, got ", patch);
  const int64_t h0 = heat0.size(0), w0 = heat0.size(1), h1 = heat1.size(0), w1 = heat1.size(1);
  const ViewWarp to1 = WarpGrid(h_1_from_0, h0, w0, h1, w1, heat1.options());
  const ViewWarp to0 = WarpGrid(h_1_from_0.inv(), h1, w1, h0, w0, heat0.options());
  const torch::Tensor cosine = (PatchCosineLoss(heat0, Warped(heat1, to1), to1.inside, patch) +
                                PatchCosineLoss(heat1, Warped(heat0, to0), to0.inside, patch)) /
                               2;
  return cosine + (PeakinessLoss(heat0, patch) + PeakinessLoss(heat1, patch)) / 2;
}

torch::Tensor CrossViewScores(const torch::Tensor& own, const torch::Tensor& other, const cv::Matx33d& h_other_from_own,
                              int tolerance) {
  Require(own.dim() == 2 && other.dim() == 2, "CrossViewScores: expected [H, W] score maps");
  Require(tolerance >= 0, "CrossViewScores: tolerance must be >= 0, got ", tolerance);
  torch::NoGradGuard no_grad;
  const ViewWarp warp = WarpGrid(h_other_from_own, own.size(0), own.size(1), other.size(0), other.size(1), other.options());
  torch::Tensor other_here = Warped(other, warp);
  if (tolerance > 0)
    other_here = F::max_pool2d(other_here.unsqueeze(0).unsqueeze(0),
                               F::MaxPool2dFuncOptions(2 * tolerance + 1).stride(1).padding(tolerance))
                     .view_as(own);
  const torch::Tensor both = (own.clamp_min(0) * other_here.clamp_min(0)).sqrt();
  return torch::where(warp.inside, both, torch::full_like(both, -1));
}

torch::Tensor CrossViewCellLabels(const torch::Tensor& scores, const std::vector<cv::Matx33d>& h_1_from_0,
                                  int nms_radius, double threshold, int border, int tolerance) {
  const int64_t b = static_cast<int64_t>(h_1_from_0.size());
  Require(scores.dim() == 3 && scores.size(0) == 2 * b, "CrossViewCellLabels: expected [2B, H, W] scores of B pairs");
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> cross(static_cast<size_t>(2 * b));
  for (int64_t i = 0; i < b; ++i) {
    const cv::Matx33d& h = h_1_from_0[static_cast<size_t>(i)];
    cross[static_cast<size_t>(i)] = CrossViewScores(scores[i], scores[b + i], h, tolerance);
    cross[static_cast<size_t>(b + i)] = CrossViewScores(scores[b + i], scores[i], h.inv(), tolerance);
  }
  const torch::Tensor s = torch::stack(cross);
  torch::Tensor labels = CellLabels(s, nms_radius, threshold, border);
  // A cell is ignored when its centre pixel (4, 4 inside it) has no counterpart in the other view.
  const int64_t h = labels.size(1), w = labels.size(2);
  const torch::Tensor centre = s.slice(1, 4, h * 8, 8).slice(2, 4, w * 8, 8) < 0;
  return labels.masked_fill(centre, kIgnoredCell);
}

namespace {
// The mean over the rows of -sum_k w_k log_p_k, w the bilinear weights of each row's true offset
// `target` [N, 2] (px from the window's centre) on the window's pixel steps [K, 2]; rows whose
// target falls outside the window count as zero.
torch::Tensor WindowCrossEntropy(const WindowDistribution& win, const torch::Tensor& target) {
  const torch::Tensor d = (win.steps.unsqueeze(0) - target.detach().unsqueeze(1)).abs();  // [N, K, 2]
  const torch::Tensor w = (1 - d).clamp_min(0).prod(2);
  const torch::Tensor total = w.sum(1, true);
  return (-(w / total.clamp_min(1e-6)) * win.log_p).sum(1).mean();
}
}  // namespace

torch::Tensor FineMatchLoss(const torch::Tensor& kp0, const torch::Tensor& kp1, const torch::Tensor& fine0,
                            const torch::Tensor& fine1, const torch::Tensor& positives, const cv::Matx33d& h_1_from_0,
                            double* distance, double cross_entropy_weight, double temperature) {
  Require(kp0.dim() == 2 && kp1.dim() == 2 && fine0.dim() == 3 && fine1.dim() == 3,
          "FineMatchLoss: expected keypoints [N, 2] and fine maps [C, H, W]");
  Require(cross_entropy_weight >= 0, "FineMatchLoss: the cross-entropy weight must be >= 0");
  if (positives.size(0) == 0) {
    if (distance) *distance = 0;
    return (fine0.sum() + fine1.sum()) * 0;
  }
  constexpr double eps = 0.5;
  const torch::Tensor i = positives.select(1, 0).to(kp0.device()), j = positives.select(1, 1).to(kp0.device());
  const torch::Tensor p0 = torch::round(kp0.index_select(0, i)), p1 = torch::round(kp1.index_select(0, j));
  const WindowDistribution win1 = WindowSoftmax(FineAt(fine0, p0), fine1, p1, FineNetImpl::kRadius, temperature);
  const WindowDistribution win0 = WindowSoftmax(FineAt(fine1, p1), fine0, p0, FineNetImpl::kRadius, temperature);
  // The truth in each direction, as an offset from the window's centre; the moves are
  // WindowCorrelation's (the softmax's expectation). ProjectPoints is differentiable away from
  // the horizon (the views keep both images in front).
  const torch::Tensor t1 = ProjectPoints(p0, h_1_from_0) - p1, t0 = ProjectPoints(p1, Invert(h_1_from_0)) - p0;
  const torch::Tensor r1 = t1 - win1.Mean(), r0 = t0 - win0.Mean();
  const torch::Tensor d = torch::cat({r1, r0}, 0).pow(2).sum(1);
  if (distance) *distance = torch::sqrt(d.detach()).mean().item<double>();
  torch::Tensor loss = (torch::sqrt(d + eps * eps) - eps).mean();
  if (cross_entropy_weight > 0)
    loss = loss + cross_entropy_weight * 0.5 * (WindowCrossEntropy(win1, t1) + WindowCrossEntropy(win0, t0));
  return loss;
}

}  // namespace mapglue
