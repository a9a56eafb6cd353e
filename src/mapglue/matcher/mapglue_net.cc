#include <torch/torch.h>

#include "mapglue/matcher/mapglue_net.h"

#include <cmath>

#include "mapglue/core/error.h"
#include "mapglue/matcher/graphs.h"

namespace mapglue {

MapGlueNetImpl::MapGlueNetImpl(const MatcherConfig& config) : config_(config) {
  config.Check();
  const int d = config.descriptor_dim, heads = config.num_heads;
  if (config.semantic_dim > 0)
    fusion = register_module("fusion", SemanticFusion(config.input_dim, config.semantic_dim, config.input_dim));
  if (config.input_dim != d) input_proj = register_module("input_proj", torch::nn::Linear(config.input_dim, d));
  posenc = register_module("posenc", LearnableFourierPositionalEncoding(2, d / heads));
  transformers = register_module("transformers", torch::nn::ModuleList());
  log_assignment = register_module("log_assignment", torch::nn::ModuleList());
  token_confidence = register_module("token_confidence", torch::nn::ModuleList());
  std::vector<float> thresholds;
  for (int l = 0; l < config.n_layers; ++l) {
    transformers->push_back(TransformerLayer(d, heads));
    log_assignment->push_back(MatchAssignment(d));
    if (l + 1 < config.n_layers) token_confidence->push_back(TokenConfidence(d));
    // LightGlue's per-layer confidence threshold: 0.8 + 0.1 exp(-4 l / L), clipped to [0, 1].
    thresholds.push_back(static_cast<float>(std::clamp(0.8 + 0.1 * std::exp(-4.0 * l / config.n_layers), 0.0, 1.0)));
  }
  confidence_thresholds = register_buffer("confidence_thresholds", torch::tensor(thresholds));
}

void MapGlueNetImpl::InitForTraining(double temperature) {
  Require(temperature > 0, "matcher: the initial temperature must be > 0, got ", temperature);
  torch::NoGradGuard no_grad;
  const int d = config_.descriptor_dim;
  auto zero_branch = [](const torch::nn::Sequential& ffn) {
    auto last = ffn->ptr(ffn->size() - 1)->as<torch::nn::Linear>();
    last->weight.zero_();
    last->bias.zero_();
  };
  for (size_t l = 0; l < transformers->size(); ++l) {
    auto layer = transformers[l]->as<TransformerLayer>();
    zero_branch(layer->self_attn->ffn);
    zero_branch(layer->cross_attn->ffn);
    auto head = log_assignment[l]->as<MatchAssignment>();
    // Similarity divides each side by d^(1/4): a gain g gives g^2 <d0, d1> / sqrt(d).
    head->final_proj->weight.copy_(torch::eye(d) * std::sqrt(std::sqrt(static_cast<double>(d)) / temperature));
    head->final_proj->bias.zero_();
    head->matchability->weight.zero_();
    head->matchability->bias.fill_(2.0);
  }
}

void MapGlueNetImpl::SetBFloat16(bool on) {
  bf16_ = on;
  transformers->to(on ? torch::kBFloat16 : torch::kFloat32);
}

torch::Tensor MapGlueNetImpl::Head(int layer, const torch::Tensor& desc0, const torch::Tensor& desc1,
                                   const torch::Tensor& valid0, const torch::Tensor& valid1) {
  auto head = log_assignment[layer]->as<MatchAssignment>();
  if (config_.lightglue_head) return head->LogAssignment(desc0, desc1);
  return LogDualSoftmax(head->Similarity(desc0, desc1), valid0, valid1);
}

namespace {

// [B, 1, P, Q] additive attention bias from an adjacency [B, P, Q] and the padding of both sides
// (undefined when everything is connected).
torch::Tensor CombineMask(torch::Tensor graph, const torch::Tensor& valid_rows, const torch::Tensor& valid_cols,
                          torch::ScalarType dtype) {
  if (valid_rows.defined() && valid_cols.defined()) {
    const torch::Tensor pad = valid_rows.unsqueeze(2) & valid_cols.unsqueeze(1);
    graph = graph.defined() ? graph & pad : pad;
  }
  return graph.defined() ? MaskToBias(graph.unsqueeze(1), dtype) : graph;
}

// No matches for sets of m and n points (B = 1).
MutualMatches NoMatches(int64_t m, int64_t n, const torch::TensorOptions& options) {
  MutualMatches none;
  none.matches0 = torch::full({1, m}, -1, options.dtype(torch::kLong));
  none.matches1 = torch::full({1, n}, -1, options.dtype(torch::kLong));
  none.scores0 = torch::zeros({1, m}, options.dtype(torch::kFloat32));
  none.scores1 = torch::zeros({1, n}, options.dtype(torch::kFloat32));
  return none;
}

// Matches among the points kept by pruning (ind0, ind1: their original indices) as matches among
// all m_all and n_all original points (B = 1); pruned points are unmatched with score 0.
MutualMatches ToOriginalIndices(const MutualMatches& m, const torch::Tensor& ind0, const torch::Tensor& ind1,
                                int64_t m_all, int64_t n_all) {
  MutualMatches full;
  full.matches0 = torch::full({1, m_all}, -1, m.matches0.options());
  full.matches1 = torch::full({1, n_all}, -1, m.matches1.options());
  full.scores0 = torch::zeros({1, m_all}, m.scores0.options());
  full.scores1 = torch::zeros({1, n_all}, m.scores1.options());
  const torch::Tensor v0 = m.matches0[0] >= 0, v1 = m.matches1[0] >= 0;
  full.matches0[0].index_put_({ind0.index({v0})}, ind1.index({m.matches0[0].index({v0})}));
  full.matches1[0].index_put_({ind1.index({v1})}, ind0.index({m.matches1[0].index({v1})}));
  full.scores0[0].index_put_({ind0}, m.scores0[0]);
  full.scores1[0].index_put_({ind1}, m.scores1[0]);
  return full;
}

}  // namespace

bool MapGlueNetImpl::CheckIfStop(const torch::Tensor& confidence0, const torch::Tensor& confidence1, int layer,
                                 int64_t num_points) {
  const torch::Tensor confident = torch::cat({confidence0, confidence1}, -1) >= confidence_thresholds[layer];
  const double ratio = 1.0 - (~confident).sum().item<double>() / static_cast<double>(num_points);
  return ratio > config_.depth_confidence;
}

torch::Tensor MapGlueNetImpl::PruningMask(const torch::Tensor& desc, const torch::Tensor& confidence, int layer) {
  auto head = log_assignment[layer]->as<MatchAssignment>();
  return (head->Matchability(desc.to(torch::kFloat32)) > 1.0 - config_.width_confidence) |
         (confidence <= confidence_thresholds[layer]);
}

MatcherOutput MapGlueNetImpl::forward(const MatcherInput& in, bool record) {
  const MatcherConfig& c = config_;
  Require(in.keypoints0.dim() == 3 && in.keypoints1.dim() == 3, "matcher: keypoints must be [B, N, 2]");
  Require(in.descriptors0.size(-1) == c.input_dim && in.descriptors1.size(-1) == c.input_dim,
          "matcher: descriptors have ", in.descriptors0.size(-1), " channels, the model expects ", c.input_dim);
  MatcherOutput out;
  if (in.keypoints0.size(1) == 0 || in.keypoints1.size(1) == 0) {
    Require(in.keypoints0.size(0) == 1, "matcher: empty keypoint sets are supported for batch 1 only");
    out.matches = NoMatches(in.keypoints0.size(1), in.keypoints1.size(1), in.keypoints0.options());
    out.descriptors0 = in.descriptors0, out.descriptors1 = in.descriptors1;
    return out;
  }
  torch::Tensor kpts0 = in.keypoints0, kpts1 = in.keypoints1;
  torch::Tensor desc0 = in.descriptors0.contiguous(), desc1 = in.descriptors1.contiguous();
  if (fusion) {
    Require(in.semantic0.defined() && in.semantic1.defined(), "this matcher fuses semantic descriptors (Eq. 3): ",
            "semantic0/semantic1 are required");
    desc0 = fusion(desc0, in.semantic0), desc1 = fusion(desc1, in.semantic1);
  }
  if (input_proj) desc0 = input_proj(desc0), desc1 = input_proj(desc1);
  torch::Tensor enc0 = posenc(NormalizeKeypoints(kpts0, in.image_size0));
  torch::Tensor enc1 = posenc(NormalizeKeypoints(kpts1, in.image_size1));
  out.encoding0 = enc0, out.encoding1 = enc1;
  if (bf16_) {
    desc0 = desc0.to(torch::kBFloat16), desc1 = desc1.to(torch::kBFloat16);
    enc0 = enc0.to(torch::kBFloat16), enc1 = enc1.to(torch::kBFloat16);
  }
  torch::Tensor valid0 = in.valid0, valid1 = in.valid1;
  const bool padded = valid0.defined() || valid1.defined();
  if (padded) {
    if (!valid0.defined()) valid0 = torch::ones({kpts0.size(0), kpts0.size(1)}, kpts0.options().dtype(torch::kBool));
    if (!valid1.defined()) valid1 = torch::ones({kpts1.size(0), kpts1.size(1)}, kpts1.options().dtype(torch::kBool));
  }

  // Cross-attention graph: fixed over the layers.
  torch::Tensor cross01, cross10;
  const bool semantic = c.semantic_graph && in.semantic0.defined() && in.semantic1.defined();
  if (semantic) std::tie(cross01, cross10) = SemanticGraphs(in.semantic0, in.semantic1, c.semantic_fraction, valid0, valid1);
  const torch::ScalarType dtype = desc0.scalar_type();
  cross01 = CombineMask(cross01, valid0, valid1, dtype);
  cross10 = CombineMask(cross10, valid1, valid0, dtype);

  // Intra-image graph radii per layer and image (Eq. 4), from each image's largest distance.
  torch::Tensor eps0_0, eps0_1;
  if (c.intra_graph) {
    eps0_0 = LargestKeypointDistance(kpts0, valid0);
    eps0_1 = LargestKeypointDistance(kpts1, valid1);
  }
  // Self-attention of one image at one layer: dense while eps_l covers the whole image (l <= L/2),
  // then restricted to the radius graph, computed sparsely (LocalAttention) where that pays.
  const int half = c.n_layers / 2;
  auto self_attend = [&](SelfBlock& block, const torch::Tensor& desc, const torch::Tensor& enc,
                         const torch::Tensor& kpts, const torch::Tensor& eps0, const torch::Tensor& valid,
                         int layer) {
    if (!c.intra_graph || layer <= half) return block->forward(desc, enc, CombineMask({}, valid, valid, dtype));
    const torch::Tensor eps = torch::clamp_min(eps0 * std::pow(0.5, layer - half), c.eps_min);
    if (!padded && kpts.size(0) == 1) {
      // The 3 x 3 cells around a query hold about (3 eps)^2 / area of the points.
      const double e = eps.item<double>();
      const torch::Tensor extent = std::get<0>(kpts[0].max(0)) - std::get<0>(kpts[0].min(0));
      const double area = std::max(1.0, (extent[0] * extent[1]).item<double>());
      if (9 * e * e < 0.5 * area) return block->ForwardLocal(desc, enc, kpts, e);
    }
    return block->forward(desc, enc, CombineMask(RadiusGraph(kpts, eps), valid, valid, dtype));
  };

  // Pruning bookkeeping (B = 1, no padding): indices of the points still in play.
  const bool adaptive = !padded && kpts0.size(0) == 1 && (c.depth_confidence > 0 || c.width_confidence > 0);
  torch::Tensor ind0 = torch::arange(kpts0.size(1), kpts0.options().dtype(torch::kLong));
  torch::Tensor ind1 = torch::arange(kpts1.size(1), kpts1.options().dtype(torch::kLong));
  const int64_t total_points = kpts0.size(1) + kpts1.size(1);

  int layer = 0;
  for (; layer < c.n_layers; ++layer) {
    auto block = transformers[layer]->as<TransformerLayer>();
    desc0 = self_attend(block->self_attn, desc0, enc0, kpts0, eps0_0, valid0, layer);
    desc1 = self_attend(block->self_attn, desc1, enc1, kpts1, eps0_1, valid1, layer);
    std::tie(desc0, desc1) = block->cross_attn->forward(desc0, desc1, cross01, cross10);
    if (record) out.layer_descriptors.emplace_back(desc0, desc1);
    if (layer + 1 == c.n_layers || !adaptive) continue;

    auto confidence = token_confidence[layer]->as<TokenConfidence>();
    const torch::Tensor conf0 = confidence->forward(desc0.to(torch::kFloat32));
    const torch::Tensor conf1 = confidence->forward(desc1.to(torch::kFloat32));
    if (c.depth_confidence > 0 && CheckIfStop(conf0, conf1, layer, total_points)) break;
    if (c.width_confidence > 0) {
      const torch::Tensor keep0 = PruningMask(desc0, conf0, layer)[0].nonzero().squeeze(-1);
      const torch::Tensor keep1 = PruningMask(desc1, conf1, layer)[0].nonzero().squeeze(-1);
      if (keep0.size(0) == 0 || keep1.size(0) == 0) {  // nothing left to match on one side
        out.layers_run = layer + 1;
        out.matches = NoMatches(in.keypoints0.size(1), in.keypoints1.size(1), in.keypoints0.options());
        out.descriptors0 = desc0.index_select(1, keep0).to(torch::kFloat32);
        out.descriptors1 = desc1.index_select(1, keep1).to(torch::kFloat32);
        return out;
      }
      ind0 = ind0.index_select(0, keep0), ind1 = ind1.index_select(0, keep1);
      desc0 = desc0.index_select(1, keep0), desc1 = desc1.index_select(1, keep1);
      kpts0 = kpts0.index_select(1, keep0), kpts1 = kpts1.index_select(1, keep1);
      enc0 = enc0.index_select(3, keep0), enc1 = enc1.index_select(3, keep1);
    }
  }
  out.layers_run = std::min(layer + 1, c.n_layers);
  const int head_layer = out.layers_run - 1;
  desc0 = desc0.to(torch::kFloat32), desc1 = desc1.to(torch::kFloat32);
  out.descriptors0 = desc0, out.descriptors1 = desc1;
  out.log_scores = Head(head_layer, desc0, desc1, valid0, valid1);
  torch::Tensor core = out.log_scores;
  if (c.lightglue_head) core = core.slice(1, 0, core.size(1) - 1).slice(2, 0, core.size(2) - 1);
  out.matches = FilterMatches(core, c.filter_threshold);
  if (adaptive && (ind0.size(0) < in.keypoints0.size(1) || ind1.size(0) < in.keypoints1.size(1)))
    out.matches = ToOriginalIndices(out.matches, ind0, ind1, in.keypoints0.size(1), in.keypoints1.size(1));
  return out;
}

}  // namespace mapglue
