#include <torch/torch.h>

#include "mapglue/matcher/transformer.h"

#include <algorithm>
#include <cmath>
#include <vector>

namespace mapglue {

namespace F = torch::nn::functional;
using torch::indexing::Slice;

torch::Tensor NormalizeKeypoints(const torch::Tensor& keypoints, const torch::Tensor& size) {
  const torch::Tensor s = size.to(keypoints.scalar_type()).unsqueeze(-2);  // [B, 1, 2]
  const torch::Tensor shift = s / 2;
  const torch::Tensor scale = std::get<0>(s.max(-1, /*keepdim=*/true)) / 2;
  return (keypoints - shift) / scale;
}

LearnableFourierPositionalEncodingImpl::LearnableFourierPositionalEncodingImpl(int dims, int head_dim) {
  Wr = register_module("Wr", torch::nn::Linear(torch::nn::LinearOptions(dims, head_dim / 2).bias(false)));
}

torch::Tensor LearnableFourierPositionalEncodingImpl::forward(const torch::Tensor& normalized_keypoints) {
  const torch::Tensor projected = Wr(normalized_keypoints);  // [B, N, d/2]
  const torch::Tensor emb = torch::stack({torch::cos(projected), torch::sin(projected)}, 0).unsqueeze(-3);
  return emb.repeat_interleave(2, -1);  // [2, B, 1, N, d]
}

torch::Tensor ApplyRotary(const torch::Tensor& freqs, const torch::Tensor& t) {
  const torch::Tensor pairs = t.unflatten(-1, {-1, 2});
  const torch::Tensor rotated =
      torch::stack({-pairs.select(-1, 1), pairs.select(-1, 0)}, -1).flatten(-2);
  return t * freqs[0] + rotated * freqs[1];
}

namespace {
// softmax(sim + mask) v for an undefined, bool or bias mask; overwrites `sim`.
torch::Tensor Weighted(torch::Tensor sim, const torch::Tensor& mask, const torch::Tensor& v) {
  if (!mask.defined()) return torch::matmul(torch::softmax(sim, -1), v);
  return torch::matmul(MaskedSoftmax(std::move(sim), mask), v);
}
}  // namespace

torch::Tensor ChunkedAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                               const torch::Tensor& mask, double scale) {
  // Rows of queries per chunk: their [B, H, rows, Nk] scores take at most about 4 MiB. At 2,048
  // points the whole score matrix (64 MiB in fp32) leaves the caches, and the softmax and the
  // second matmul then run at memory speed (9 dense layers: 21.8 s against 3.3 s at 1,024).
  const int64_t per_row = q.numel() / std::max<int64_t>(1, q.size(-2) * q.size(-1)) * k.size(-2) * q.element_size();
  const int64_t rows = std::max<int64_t>(32, (int64_t{4} << 20) / std::max<int64_t>(1, per_row));
  const torch::Tensor kt = k.transpose(-2, -1);
  // The scores scaled in place, and not at all at scale 1 (the cross blocks fold it into q and k).
  const auto scores = [&](const torch::Tensor& rows_of_q) {
    torch::Tensor sim = torch::matmul(rows_of_q, kt);
    return scale == 1.0 ? sim : sim.mul_(scale);
  };
  const int64_t n = q.size(-2);
  if (n <= rows) return Weighted(scores(q), mask, v);
  std::vector<torch::Tensor> parts;
  for (int64_t start = 0; start < n; start += rows) {
    const int64_t len = std::min(rows, n - start);
    const torch::Tensor m = !mask.defined() || mask.size(-2) == 1 ? mask : mask.narrow(-2, start, len);
    parts.push_back(Weighted(scores(q.narrow(-2, start, len)), m, v));
  }
  return torch::cat(parts, -2);
}

torch::Tensor Attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                        const torch::Tensor& mask) {
  return ChunkedAttention(q, k, v, mask, 1.0 / std::sqrt(static_cast<double>(q.size(-1))));
}

torch::Tensor MaskToBias(const torch::Tensor& mask, torch::ScalarType dtype) {
  if (!mask.defined()) return mask;
  const torch::Tensor usable = mask | mask.any(-1, /*keepdim=*/true).logical_not();
  return torch::zeros(mask.sizes(), mask.options().dtype(dtype))
      .masked_fill_(usable.logical_not(), -std::numeric_limits<float>::infinity());
}

torch::Tensor MaskedSoftmax(torch::Tensor sim, const torch::Tensor& mask) {
  if (mask.is_floating_point()) return torch::softmax(sim.add_(mask), -1);
  // exp(-inf) = 0: masked pairs get exactly zero weight. A fully masked row would be 0/0: its
  // weights are set to 0 (only padding can produce one; the check is cheap next to the softmax).
  sim.masked_fill_(mask.logical_not(), -std::numeric_limits<float>::infinity());
  torch::Tensor attn = torch::softmax(sim, -1);
  if (!mask.any(-1).all().item<bool>()) attn = attn.nan_to_num(0.0);
  return attn;
}

torch::Tensor LocalAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                             const torch::Tensor& keypoints, double eps) {
  const int64_t n = keypoints.size(1);
  const torch::Tensor pts = keypoints[0].to(torch::kCPU, torch::kFloat32).contiguous();
  const auto p = pts.accessor<float, 2>();
  // Cells of eps px; a pair within eps lies in the same or a neighbouring cell.
  float x0 = p[0][0], y0 = p[0][1];
  for (int64_t i = 1; i < n; ++i) x0 = std::min(x0, p[i][0]), y0 = std::min(y0, p[i][1]);
  std::vector<int64_t> cx(n), cy(n);
  int64_t ncx = 1, ncy = 1;
  for (int64_t i = 0; i < n; ++i) {
    cx[i] = static_cast<int64_t>((p[i][0] - x0) / eps), cy[i] = static_cast<int64_t>((p[i][1] - y0) / eps);
    ncx = std::max(ncx, cx[i] + 1), ncy = std::max(ncy, cy[i] + 1);
  }
  std::vector<std::vector<int64_t>> members(ncx * ncy);
  for (int64_t i = 0; i < n; ++i) members[cy[i] * ncx + cx[i]].push_back(i);
  std::vector<int64_t> cells;
  std::vector<std::vector<int64_t>> keys;
  size_t nq = 0, nk = 0;
  for (int64_t c = 0; c < ncx * ncy; ++c) {
    if (members[c].empty()) continue;
    std::vector<int64_t> near;
    const int64_t gx = c % ncx, gy = c / ncx;
    for (int64_t yy = std::max<int64_t>(0, gy - 1); yy <= std::min(ncy - 1, gy + 1); ++yy)
      for (int64_t xx = std::max<int64_t>(0, gx - 1); xx <= std::min(ncx - 1, gx + 1); ++xx)
        near.insert(near.end(), members[yy * ncx + xx].begin(), members[yy * ncx + xx].end());
    cells.push_back(c);
    nq = std::max(nq, members[c].size()), nk = std::max(nk, near.size());
    keys.push_back(std::move(near));
  }
  // Padded [C, nq] query and [C, nk] key indices (padding points at index 0, masked out).
  const int64_t nc = static_cast<int64_t>(cells.size());
  torch::Tensor qi = torch::zeros({nc, static_cast<int64_t>(nq)}, torch::kLong);
  torch::Tensor ki = torch::zeros({nc, static_cast<int64_t>(nk)}, torch::kLong);
  torch::Tensor q_ok = torch::zeros({nc, static_cast<int64_t>(nq)}, torch::kBool);
  torch::Tensor k_ok = torch::zeros({nc, static_cast<int64_t>(nk)}, torch::kBool);
  auto qa = qi.accessor<int64_t, 2>(), ka = ki.accessor<int64_t, 2>();
  auto qo = q_ok.accessor<bool, 2>(), ko = k_ok.accessor<bool, 2>();
  for (int64_t c = 0; c < nc; ++c) {
    const auto& m = members[cells[c]];
    for (size_t j = 0; j < m.size(); ++j) qa[c][j] = m[j], qo[c][j] = true;
    for (size_t j = 0; j < keys[c].size(); ++j) ka[c][j] = keys[c][j], ko[c][j] = true;
  }
  const torch::Device device = q.device();
  qi = qi.to(device), ki = ki.to(device), q_ok = q_ok.to(device), k_ok = k_ok.to(device);
  const int64_t h = q.size(1), d = q.size(3);
  auto gather = [&](const torch::Tensor& t, const torch::Tensor& index) {
    return t[0].index_select(1, index.flatten()).view({h, nc, index.size(1), d});
  };
  const torch::Tensor kp = keypoints[0];
  const torch::Tensor dist = (kp.index_select(0, qi.flatten()).view({nc, -1, 1, 2}) -
                              kp.index_select(0, ki.flatten()).view({nc, 1, -1, 2}))
                                 .pow(2)
                                 .sum(-1);  // [C, nq, nk]
  const torch::Tensor mask = (dist <= eps * eps) & k_ok.unsqueeze(1) & q_ok.unsqueeze(2);
  const double scale = 1.0 / std::sqrt(static_cast<double>(d));
  const torch::Tensor sim = torch::matmul(gather(q, qi), gather(k, ki).transpose(-2, -1)) * scale;
  const torch::Tensor out = torch::matmul(MaskedSoftmax(sim, mask.unsqueeze(0)), gather(v, ki));  // [H, C, nq, d]
  // Each point is the query of exactly one cell: scatter the valid rows back.
  const torch::Tensor rows = q_ok.flatten().nonzero().squeeze(1);
  torch::Tensor result = torch::empty({h, n, d}, q.options());
  result.index_copy_(1, qi.flatten().index_select(0, rows), out.view({h, -1, d}).index_select(1, rows));
  return result.unsqueeze(0);
}

torch::nn::Sequential MakeFfn(int dim) {
  torch::nn::Sequential ffn;
  ffn->push_back("0", torch::nn::Linear(2 * dim, 2 * dim));
  ffn->push_back("1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({2 * dim}).elementwise_affine(true)));
  ffn->push_back("2", torch::nn::GELU());
  ffn->push_back("3", torch::nn::Linear(2 * dim, dim));
  return ffn;
}

torch::Tensor RunFfn(torch::nn::Sequential& ffn, const torch::Tensor& x) {
  const torch::Tensor h = ffn[0]->as<torch::nn::LinearImpl>()->forward(x);
  auto* norm = ffn[1]->as<torch::nn::LayerNormImpl>();
  torch::Tensor normed;
  if (h.scalar_type() == torch::kBFloat16) {
    // libtorch's bf16 layer norm on the CPU is about 10x slower than converting to fp32 and back.
    const auto& o = norm->options;
    normed = torch::layer_norm(h.to(torch::kFloat32), o.normalized_shape(), norm->weight.to(torch::kFloat32),
                               norm->bias.to(torch::kFloat32), o.eps())
                 .to(torch::kBFloat16);
  } else {
    normed = norm->forward(h);
  }
  return ffn[3]->as<torch::nn::LinearImpl>()->forward(torch::gelu(normed));
}

SelfBlockImpl::SelfBlockImpl(int dim, int heads_) : heads(heads_) {
  Wqkv = register_module("Wqkv", torch::nn::Linear(dim, 3 * dim));
  out_proj = register_module("out_proj", torch::nn::Linear(dim, dim));
  ffn = register_module("ffn", MakeFfn(dim));
}

template <typename Attend>
torch::Tensor SelfBlockImpl::Run(const torch::Tensor& x, const torch::Tensor& encoding, Attend&& attend) {
  // Output channel c = h * 3 * d + j * 3 + {0: q, 1: k, 2: v} (LightGlue's interleaved layout).
  const torch::Tensor qkv = Wqkv(x).unflatten(-1, {heads, -1, 3}).transpose(1, 2);  // [B, H, N, d, 3]
  const torch::Tensor q = ApplyRotary(encoding, qkv.select(-1, 0));
  const torch::Tensor k = ApplyRotary(encoding, qkv.select(-1, 1));
  const torch::Tensor v = qkv.select(-1, 2);
  const torch::Tensor context = attend(q, k, v);
  const torch::Tensor message = out_proj(context.transpose(1, 2).flatten(-2));
  return x + RunFfn(ffn, torch::cat({x, message}, -1));
}

torch::Tensor SelfBlockImpl::forward(const torch::Tensor& x, const torch::Tensor& encoding,
                                     const torch::Tensor& mask) {
  return Run(x, encoding, [&](const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v) {
    return Attention(q, k, v, mask);
  });
}

torch::Tensor SelfBlockImpl::ForwardLocal(const torch::Tensor& x, const torch::Tensor& encoding,
                                          const torch::Tensor& keypoints, double eps) {
  return Run(x, encoding, [&](const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v) {
    return LocalAttention(q, k, v, keypoints, eps);
  });
}

CrossBlockImpl::CrossBlockImpl(int dim, int heads_) : heads(heads_) {
  to_qk = register_module("to_qk", torch::nn::Linear(dim, dim));
  to_v = register_module("to_v", torch::nn::Linear(dim, dim));
  to_out = register_module("to_out", torch::nn::Linear(dim, dim));
  ffn = register_module("ffn", MakeFfn(dim));
}

std::pair<torch::Tensor, torch::Tensor> CrossBlockImpl::forward(const torch::Tensor& x0, const torch::Tensor& x1,
                                                                const torch::Tensor& mask01,
                                                                const torch::Tensor& mask10) {
  auto split = [this](const torch::Tensor& t) { return t.unflatten(-1, {heads, -1}).transpose(1, 2); };
  const double scale = std::pow(static_cast<double>(x0.size(-1) / heads), -0.25);
  const torch::Tensor qk0 = split(to_qk(x0)) * scale, qk1 = split(to_qk(x1)) * scale;
  const torch::Tensor v0 = split(to_v(x0)), v1 = split(to_v(x1));
  // Each direction computes its own scores by chunks of rows (the softmax of the other direction
  // would run over the columns of a shared matrix, a strided and cache-hostile walk).
  const torch::Tensor m0 = ChunkedAttention(qk0, qk1, v1, mask01, 1.0);
  const torch::Tensor m1 = ChunkedAttention(qk1, qk0, v0, mask10, 1.0);
  auto merge = [this](const torch::Tensor& m) { return to_out(m.transpose(1, 2).flatten(-2)); };
  return {x0 + RunFfn(ffn, torch::cat({x0, merge(m0)}, -1)), x1 + RunFfn(ffn, torch::cat({x1, merge(m1)}, -1))};
}

TransformerLayerImpl::TransformerLayerImpl(int dim, int heads) {
  self_attn = register_module("self_attn", SelfBlock(dim, heads));
  cross_attn = register_module("cross_attn", CrossBlock(dim, heads));
}

MatchAssignmentImpl::MatchAssignmentImpl(int dim) {
  final_proj = register_module("final_proj", torch::nn::Linear(dim, dim));
  matchability = register_module("matchability", torch::nn::Linear(dim, 1));
}

torch::Tensor MatchAssignmentImpl::Similarity(const torch::Tensor& x0, const torch::Tensor& x1) {
  const double scale = std::pow(static_cast<double>(x0.size(-1)), 0.25);
  const torch::Tensor m0 = final_proj(x0) / scale, m1 = final_proj(x1) / scale;
  return torch::matmul(m0, m1.transpose(-2, -1));
}

torch::Tensor MatchAssignmentImpl::LogAssignment(const torch::Tensor& x0, const torch::Tensor& x1) {
  const torch::Tensor sim = Similarity(x0, x1);
  const torch::Tensor z0 = matchability(x0), z1 = matchability(x1);  // [B, M, 1], [B, N, 1]
  const int64_t b = sim.size(0), m = sim.size(1), n = sim.size(2);
  const torch::Tensor certainties = F::logsigmoid(z0) + F::logsigmoid(z1).transpose(1, 2);
  torch::Tensor scores = sim.new_zeros({b, m + 1, n + 1});
  scores.index_put_({Slice(), Slice(0, m), Slice(0, n)},
                    torch::log_softmax(sim, 2) + torch::log_softmax(sim, 1) + certainties);
  scores.index_put_({Slice(), Slice(0, m), n}, F::logsigmoid(-z0.squeeze(-1)));
  scores.index_put_({Slice(), m, Slice(0, n)}, F::logsigmoid(-z1.squeeze(-1)));
  return scores;
}

torch::Tensor MatchAssignmentImpl::Matchability(const torch::Tensor& x) {
  return torch::sigmoid(matchability(x)).squeeze(-1);
}

TokenConfidenceImpl::TokenConfidenceImpl(int dim) {
  token = register_module("token", torch::nn::Sequential(torch::nn::Linear(dim, 1), torch::nn::Sigmoid()));
}

torch::Tensor TokenConfidenceImpl::forward(const torch::Tensor& x) { return token->forward(x.detach()).squeeze(-1); }

torch::Tensor LogDualSoftmax(const torch::Tensor& sim, const torch::Tensor& valid0, const torch::Tensor& valid1) {
  if (!valid0.defined() && !valid1.defined()) return torch::log_softmax(sim, 2) + torch::log_softmax(sim, 1);
  torch::Tensor mask = torch::ones_like(sim, sim.options().dtype(torch::kBool));
  if (valid0.defined()) mask = mask & valid0.unsqueeze(2);
  if (valid1.defined()) mask = mask & valid1.unsqueeze(1);
  const torch::Tensor s = sim.masked_fill(~mask, -std::numeric_limits<float>::infinity());
  const torch::Tensor log_p = torch::log_softmax(s, 2) + torch::log_softmax(s, 1);
  // Padding rows/columns are -inf (probability 0), never NaN.
  return log_p.masked_fill(~mask, -std::numeric_limits<float>::infinity());
}

MutualMatches FilterMatches(const torch::Tensor& log_scores, double threshold) {
  const auto max0 = log_scores.max(2), max1 = log_scores.max(1);
  const torch::Tensor m0 = std::get<1>(max0), m1 = std::get<1>(max1);  // [B, M], [B, N]
  const int64_t m = log_scores.size(1), n = log_scores.size(2);
  const torch::Tensor indices0 = torch::arange(m, m0.options()).unsqueeze(0);
  const torch::Tensor indices1 = torch::arange(n, m1.options()).unsqueeze(0);
  const torch::Tensor mutual0 = indices0 == m1.gather(1, m0);
  const torch::Tensor mutual1 = indices1 == m0.gather(1, m1);
  const torch::Tensor zero = log_scores.new_zeros({});
  const torch::Tensor scores0 = torch::where(mutual0, std::get<0>(max0).exp(), zero);
  const torch::Tensor scores1 = torch::where(mutual1, scores0.gather(1, m1), zero);
  const torch::Tensor valid0 = mutual0 & (scores0 > threshold);
  const torch::Tensor valid1 = mutual1 & valid0.gather(1, m1);
  MutualMatches out;
  out.matches0 = torch::where(valid0, m0, torch::full_like(m0, -1));
  out.matches1 = torch::where(valid1, m1, torch::full_like(m1, -1));
  out.scores0 = scores0;
  out.scores1 = scores1;
  return out;
}

}  // namespace mapglue
