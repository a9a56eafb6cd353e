#include "mapglue/train/loss.h"

#include <torch/torch.h>

#include <cmath>

#include "mapglue/core/error.h"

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

}  // namespace mapglue
