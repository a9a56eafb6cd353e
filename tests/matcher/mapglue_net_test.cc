// Parity with LightGlue (graphs off, LightGlue head) and the properties of MapGlue's graphs and head.
#include <torch/torch.h>

#include "mapglue/matcher/mapglue_net.h"

#include <gtest/gtest.h>

#include "mapglue/core/error.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/matcher/graphs.h"
#include "test_util.h"

namespace mapglue {
namespace {

#define REQUIRE_FIXTURE(f) MAPGLUE_REQUIRE_FIXTURE(f, "lightglue.safetensors")

torch::Tensor Stored(const SafeTensors* f, const std::string& name) { return ToTorch(f->at(name)); }

double MaxAbsDiff(const torch::Tensor& a, const torch::Tensor& b) {
  EXPECT_EQ(a.sizes(), b.sizes());
  return (a.to(torch::kFloat64) - b.to(torch::kFloat64)).abs().max().item<double>();
}

MatcherConfig LightGlueConfig(double threshold) {
  MatcherConfig c;
  c.intra_graph = false;
  c.semantic_graph = false;
  c.lightglue_head = true;
  c.filter_threshold = threshold;
  return c;
}

MapGlueNet LoadedNet(const SafeTensors* f, const MatcherConfig& config) {
  MapGlueNet net(config);
  LoadStateDict(*net, *f, "", {"input.", "intermediate.", "output.", "output_th0."});
  net->eval();
  return net;
}

MatcherInput StoredInput(const SafeTensors* f) {
  MatcherInput in;
  in.keypoints0 = Stored(f, "input.keypoints0");
  in.keypoints1 = Stored(f, "input.keypoints1");
  in.descriptors0 = Stored(f, "input.descriptors0");
  in.descriptors1 = Stored(f, "input.descriptors1");
  in.image_size0 = Stored(f, "input.image_size0");
  in.image_size1 = Stored(f, "input.image_size1");
  return in;
}

// A network of `config` drawn from torch's generator seeded with `seed`, in eval mode.
MapGlueNet SeededNet(const MatcherConfig& config, uint64_t seed) {
  torch::manual_seed(seed);
  MapGlueNet net(config);
  net->eval();
  return net;
}

// m and n random keypoints in a side x side image, with random 256-d descriptors (drawn in this
// order from torch's generator).
MatcherInput RandomInput(int64_t m, int64_t n, float side) {
  MatcherInput in;
  in.keypoints0 = torch::rand({1, m, 2}) * side;
  in.keypoints1 = torch::rand({1, n, 2}) * side;
  in.descriptors0 = torch::randn({1, m, 256});
  in.descriptors1 = torch::randn({1, n, 256});
  in.image_size0 = in.image_size1 = torch::tensor({side, side}).view({1, 2});
  return in;
}

TEST(LightGlueParity, EncodingLayersAssignmentAndMatches) {
  REQUIRE_FIXTURE(f);
  torch::NoGradGuard no_grad;
  MapGlueNet net = LoadedNet(f, LightGlueConfig(0.1));
  const MatcherInput in = StoredInput(f);
  EXPECT_LT(MaxAbsDiff(NormalizeKeypoints(in.keypoints0, in.image_size0), Stored(f, "intermediate.kpts0_normalized")),
            1e-6);
  const MatcherOutput out = net->forward(in, /*record=*/true);
  EXPECT_LT(MaxAbsDiff(out.encoding0, Stored(f, "intermediate.posenc0")), 5e-6);
  EXPECT_LT(MaxAbsDiff(out.encoding1, Stored(f, "intermediate.posenc1")), 5e-6);
  ASSERT_EQ(out.layer_descriptors.size(), 9u);
  EXPECT_LT(MaxAbsDiff(out.layer_descriptors[0].first, Stored(f, "intermediate.desc0_after_layer0")), 2e-5);
  EXPECT_LT(MaxAbsDiff(out.layer_descriptors[0].second, Stored(f, "intermediate.desc1_after_layer0")), 2e-5);
  EXPECT_LT(MaxAbsDiff(out.descriptors0, Stored(f, "intermediate.desc0_after_last_layer")), 1e-4);
  EXPECT_LT(MaxAbsDiff(out.descriptors1, Stored(f, "intermediate.desc1_after_last_layer")), 1e-4);
  EXPECT_LT(MaxAbsDiff(out.log_scores, Stored(f, "output.log_assignment")), 1e-3);
  EXPECT_TRUE(torch::equal(out.matches.matches0, Stored(f, "output.matches0")));
  EXPECT_TRUE(torch::equal(out.matches.matches1, Stored(f, "output.matches1")));
  EXPECT_LT(MaxAbsDiff(out.matches.scores0, Stored(f, "output.matching_scores0")), 1e-4);
  EXPECT_LT(MaxAbsDiff(out.matches.scores1, Stored(f, "output.matching_scores1")), 1e-4);
  EXPECT_EQ((out.matches.matches0 >= 0).sum().item<int64_t>(), 37);

  MapGlueNet all = LoadedNet(f, LightGlueConfig(0.0));
  const MatcherOutput out0 = all->forward(in);
  EXPECT_TRUE(torch::equal(out0.matches.matches0, Stored(f, "output_th0.matches0")));
  EXPECT_TRUE(torch::equal(out0.matches.matches1, Stored(f, "output_th0.matches1")));
  EXPECT_LT(MaxAbsDiff(out0.matches.scores0, Stored(f, "output_th0.matching_scores0")), 1e-4);
  EXPECT_EQ((out0.matches.matches0 >= 0).sum().item<int64_t>(), 120);
}

TEST(LightGlueParity, StrictLoadingNamesTheTensor) {
  REQUIRE_FIXTURE(f);
  SafeTensors broken = *f;
  broken.source = "broken.safetensors";
  broken.tensors.erase("transformers.3.cross_attn.to_v.bias");
  MapGlueNet net(LightGlueConfig(0.1));
  try {
    LoadStateDict(*net, broken, "", {"input.", "intermediate.", "output.", "output_th0."});
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("transformers.3.cross_attn.to_v.bias"), std::string::npos) << e.what();
  }
  EXPECT_THROW(LoadStateDict(*net, *f), Error);  // the data tensors are unexpected without `ignore`
}

// ---------------------------------------------------------------------------------------------
// Graphs

TEST(Graphs, EpsScheduleFollowsEq4) {
  const auto eps = EpsSchedule(800, 9, 64);
  ASSERT_EQ(eps.size(), 9u);
  for (int l = 0; l < 4; ++l) EXPECT_DOUBLE_EQ(eps[l], 800);
  EXPECT_DOUBLE_EQ(eps[4], 800);  // 0.5^0
  EXPECT_DOUBLE_EQ(eps[5], 400);
  EXPECT_DOUBLE_EQ(eps[6], 200);
  EXPECT_DOUBLE_EQ(eps[7], 100);
  EXPECT_DOUBLE_EQ(eps[8], 64);  // 50 floored at eps_min
}

TEST(Graphs, RadiusGraphAndLargestDistance) {
  const torch::Tensor kpts = torch::tensor({0.f, 0.f, 3.f, 4.f, 30.f, 40.f}).view({1, 3, 2});
  EXPECT_FLOAT_EQ(LargestKeypointDistance(kpts, {}).item<float>(), 50.f);
  const torch::Tensor g = RadiusGraph(kpts, torch::tensor({5.f}))[0];
  EXPECT_TRUE(g[0][1].item<bool>());  // distance 5 <= 5
  EXPECT_FALSE(g[0][2].item<bool>());
  EXPECT_TRUE(g[2][2].item<bool>());  // itself
  EXPECT_TRUE(torch::equal(g, g.t()));  // undirected
}

TEST(Graphs, SemanticGraphKeepsTheTopHalfPerRow) {
  torch::manual_seed(1);
  const torch::Tensor s0 = torch::randn({1, 6, 8}), s1 = torch::randn({1, 7, 8});
  auto [g01, g10] = SemanticGraphs(s0, s1, 0.5, {}, {});
  EXPECT_EQ(g01.sizes(), (torch::IntArrayRef{1, 6, 7}));
  EXPECT_EQ(g10.sizes(), (torch::IntArrayRef{1, 7, 6}));
  EXPECT_TRUE(torch::all(g01.sum(-1) == 4).item<bool>());  // ceil(0.5 * 7)
  EXPECT_TRUE(torch::all(g10.sum(-1) == 3).item<bool>());
  // The kept ones are the most similar: every kept cosine >= every dropped one, per row.
  const torch::Tensor cos = torch::matmul(torch::nn::functional::normalize(s0, torch::nn::functional::NormalizeFuncOptions().dim(-1)),
                                          torch::nn::functional::normalize(s1, torch::nn::functional::NormalizeFuncOptions().dim(-1)).transpose(1, 2))[0];
  for (int i = 0; i < 6; ++i) {
    const torch::Tensor kept = cos[i].masked_select(g01[0][i]), dropped = cos[i].masked_select(~g01[0][i]);
    EXPECT_GE(kept.min().item<float>(), dropped.max().item<float>());
  }
  // Directed: the two graphs are not transposes of each other in general.
  EXPECT_FALSE(torch::equal(g01[0], g10[0].t()));
}

// ---------------------------------------------------------------------------------------------
// Masks are applied for real

TEST(Masks, ChunkedAttentionEqualsOnePass) {
  // 3,000 queries against 600 keys: chunks of a few hundred rows (the last one shorter), with
  // and without a per-row mask, against the one-pass formula.
  torch::manual_seed(4);
  const torch::Tensor q = torch::randn({1, 4, 3000, 16}), k = torch::randn({1, 4, 600, 16}),
                      v = torch::randn({1, 4, 600, 16});
  const torch::Tensor mask = torch::rand({1, 1, 3000, 600}) > 0.3;
  const double scale = 0.25;
  const torch::Tensor sim = torch::matmul(q, k.transpose(-2, -1)) * scale;
  const torch::Tensor dense = torch::matmul(torch::softmax(sim, -1), v);
  const torch::Tensor masked =
      torch::matmul(torch::softmax(sim.masked_fill(mask.logical_not(), -INFINITY), -1), v);
  EXPECT_LT((ChunkedAttention(q, k, v, {}, scale) - dense).abs().max().item<double>(), 1e-5);
  EXPECT_LT((ChunkedAttention(q, k, v, mask, scale) - masked).abs().max().item<double>(), 1e-5);
  EXPECT_LT((ChunkedAttention(q, k, v, MaskToBias(mask, torch::kFloat32), scale) - masked).abs().max().item<double>(),
            1e-5);
  // The scale folded into q and k (as the cross blocks do), attention at scale 1.
  EXPECT_LT((ChunkedAttention(q * 0.5, k * 0.5, v, {}, 1.0) - dense).abs().max().item<double>(), 1e-5);
}

TEST(Ffn, RunFfnIsTheModuleAndItsBf16LayerNormRunsInFp32) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(5);
  torch::nn::Sequential ffn = MakeFfn(64);
  auto* norm = ffn[1]->as<torch::nn::LayerNormImpl>();
  norm->weight.uniform_(0.5, 1.5), norm->bias.uniform_(-0.5, 0.5);  // not the identity
  const torch::Tensor x = torch::randn({1, 300, 128}) * 3;
  const torch::Tensor reference = ffn->forward(x);
  EXPECT_EQ((RunFfn(ffn, x) - reference).abs().max().item<double>(), 0.0);
  // In bf16 it follows the fp32 network as closely as the module's own bf16 pass does.
  ffn->to(torch::kBFloat16);
  const torch::Tensor xb = x.to(torch::kBFloat16);
  const double own = (ffn->forward(xb).to(torch::kFloat32) - reference).abs().max().item<double>();
  const double run = (RunFfn(ffn, xb).to(torch::kFloat32) - reference).abs().max().item<double>();
  EXPECT_EQ(RunFfn(ffn, xb).scalar_type(), torch::kBFloat16);
  EXPECT_LE(run, 1.1 * own + 1e-3) << "bf16 module " << own;
  EXPECT_LT(run, 0.05 * reference.abs().max().item<double>());
}

TEST(Masks, MaskedPairsHaveZeroWeightAndFullyMaskedRowsStayFinite) {
  torch::manual_seed(2);
  const torch::Tensor q = torch::randn({1, 1, 4, 8}), k = torch::randn({1, 1, 5, 8});
  torch::Tensor mask = torch::ones({1, 1, 4, 5}, torch::kBool);
  mask.index_put_({0, 0, 1, 3}, false);
  mask.index_put_({0, 0, 2}, false);  // row 2 fully masked
  // With v = one-hot columns, the output is exactly the attention matrix.
  const torch::Tensor v = torch::eye(5).view({1, 1, 5, 5});
  const torch::Tensor attn = Attention(q, k, v, mask)[0][0];
  EXPECT_EQ(attn[1][3].item<float>(), 0.0f);
  EXPECT_TRUE(torch::isfinite(attn).all().item<bool>());
  EXPECT_EQ(attn[2].abs().sum().item<float>(), 0.0f);
  EXPECT_NEAR(attn[0].sum().item<float>(), 1.0f, 1e-6);
  EXPECT_NEAR(attn[1].sum().item<float>(), 1.0f, 1e-6);
}

TEST(Masks, IntraGraphRestrictsSelfAttention) {
  // Moving a keypoint that is outside every other point's eps_l must not change the others'
  // descriptors in a model that runs only the graph-restricted layers.
  torch::manual_seed(3);
  MatcherConfig c;
  c.n_layers = 2;  // layer 0 dense (l < 1), layer 1 eps_0 * 0.5^0 = eps_0: use eps_min instead
  c.semantic_graph = false;
  c.eps_min = 10;
  MapGlueNet net(c);
  net->eval();
  torch::NoGradGuard no_grad;
  SelfBlock block = net->transformers[1]->as<TransformerLayer>()->self_attn;
  const torch::Tensor kpts = torch::tensor({0.f, 0.f, 5.f, 0.f, 100.f, 100.f}).view({1, 3, 2});
  const torch::Tensor desc = torch::randn({1, 3, 256});
  const torch::Tensor size = torch::tensor({200.f, 200.f}).view({1, 2});
  const torch::Tensor enc = net->posenc(NormalizeKeypoints(kpts, size));
  const torch::Tensor mask = RadiusGraph(kpts, torch::tensor({10.f})).unsqueeze(1);
  torch::Tensor desc_moved = desc.clone();
  desc_moved.index_put_({0, 2}, torch::randn({256}));
  const torch::Tensor a = block->forward(desc, enc, mask), b = block->forward(desc_moved, enc, mask);
  EXPECT_LT((a.slice(1, 0, 2) - b.slice(1, 0, 2)).abs().max().item<float>(), 1e-6);
  const torch::Tensor dense_a = block->forward(desc, enc, {}), dense_b = block->forward(desc_moved, enc, {});
  EXPECT_GT((dense_a.slice(1, 0, 2) - dense_b.slice(1, 0, 2)).abs().max().item<float>(), 1e-4);
}

TEST(Masks, LocalAttentionEqualsTheMaskedDenseOne) {
  torch::manual_seed(6);
  const int n = 300;
  const torch::Tensor kpts = torch::rand({1, n, 2}) * torch::tensor({640.f, 480.f});
  const torch::Tensor q = torch::randn({1, 4, n, 64}), k = torch::randn({1, 4, n, 64}), v = torch::randn({1, 4, n, 64});
  for (double eps : {30.0, 64.0, 150.0}) {
    const torch::Tensor mask = RadiusGraph(kpts, torch::tensor({static_cast<float>(eps)})).unsqueeze(1);
    const torch::Tensor dense = Attention(q, k, v, mask), local = LocalAttention(q, k, v, kpts, eps);
    EXPECT_LT((dense - local).abs().max().item<float>(), 1e-5) << "eps " << eps;
  }
}

TEST(Masks, SemanticGraphRestrictsCrossAttention) {
  torch::manual_seed(4);
  CrossBlock block(256, 4);
  block->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor x0 = torch::randn({1, 3, 256}), x1 = torch::randn({1, 4, 256});
  torch::Tensor g01 = torch::ones({1, 1, 3, 4}, torch::kBool);
  g01.index_put_({0, 0, torch::indexing::Slice(), 3}, false);  // nobody of image 0 looks at point 3
  const torch::Tensor g10 = torch::ones({1, 1, 4, 3}, torch::kBool);
  torch::Tensor x1_changed = x1.clone();
  x1_changed.index_put_({0, 3}, torch::randn({256}));
  const auto a = block->forward(x0, x1, g01, g10), b = block->forward(x0, x1_changed, g01, g10);
  EXPECT_LT((a.first - b.first).abs().max().item<float>(), 1e-6);
}

TEST(Head, DualSoftmaxAndMutualMatches) {
  // Two clear matches; row 2 is flat (P = 1/4 * 1/3 < tau).
  torch::Tensor sim = torch::zeros({1, 3, 4});
  sim.index_put_({0, 0, 0}, 8.0);
  sim.index_put_({0, 1, 1}, 8.0);
  const torch::Tensor log_p = LogDualSoftmax(sim, {}, {});
  const torch::Tensor p = log_p.exp()[0];
  const torch::Tensor row = torch::softmax(sim, 2)[0], col = torch::softmax(sim, 1)[0];
  EXPECT_LT((p - row * col).abs().max().item<float>(), 1e-6);
  const MutualMatches m = FilterMatches(log_p, 0.1);
  EXPECT_EQ(m.matches0[0][0].item<int64_t>(), 0);
  EXPECT_EQ(m.matches0[0][1].item<int64_t>(), 1);
  EXPECT_EQ(m.matches0[0][2].item<int64_t>(), -1);
  EXPECT_NEAR(m.scores0[0][2].item<float>(), 1.0 / 12, 1e-6);  // mutual, but below tau
  // Padding: invalid columns never match and never give NaN.
  const torch::Tensor valid1 = torch::tensor({true, true, true, false}).view({1, 4});
  const torch::Tensor padded = LogDualSoftmax(sim, {}, valid1);
  EXPECT_FALSE(torch::isnan(padded).any().item<bool>());
  EXPECT_EQ(FilterMatches(padded, 0.0).matches1[0][3].item<int64_t>(), -1);
}

TEST(Init, TrainingInitIsTheDualSoftmaxOfTheDescriptors) {
  // Random weights, then the training init: every layer passes its input through and the head is
  // <d0, d1> / T, whatever the keypoints (the graphs and the encoding have nothing to act on).
  MatcherConfig c;
  c.n_layers = 3, c.descriptor_dim = c.input_dim = 64, c.num_heads = 4;
  MapGlueNet net = SeededNet(c, 3);
  MatcherInput in;
  in.keypoints0 = torch::rand({1, 40, 2}) * 300, in.keypoints1 = torch::rand({1, 30, 2}) * 300;
  in.descriptors0 = torch::nn::functional::normalize(torch::randn({1, 40, 64}),
                                                     torch::nn::functional::NormalizeFuncOptions().dim(-1));
  in.descriptors1 = torch::nn::functional::normalize(torch::randn({1, 30, 64}),
                                                     torch::nn::functional::NormalizeFuncOptions().dim(-1));
  in.image_size0 = in.image_size1 = torch::tensor({{320.f, 320.f}});
  const double temperature = 0.1;
  const torch::Tensor expected =
      LogDualSoftmax(torch::matmul(in.descriptors0, in.descriptors1.transpose(1, 2)) / temperature, {}, {});
  torch::NoGradGuard no_grad;
  EXPECT_GT(MaxAbsDiff(net->forward(in).log_scores, expected), 0.1);  // the random net is not
  net->InitForTraining(temperature);
  const MatcherOutput out = net->forward(in, /*record=*/true);
  EXPECT_LT(MaxAbsDiff(out.log_scores, expected), 1e-4);
  ASSERT_EQ(out.layer_descriptors.size(), 3u);
  EXPECT_LT(MaxAbsDiff(out.layer_descriptors[1].first, in.descriptors0), 1e-6);
  EXPECT_THROW(net->InitForTraining(0), Error);
}

TEST(Adaptive, EarlyStoppingAndPruningKeepIndicesOfTheFullSets) {
  MatcherConfig c;
  c.filter_threshold = 0.0;
  MapGlueNet net = SeededNet(c, 7);
  torch::NoGradGuard no_grad;
  const MatcherInput in = RandomInput(200, 150, 400);
  EXPECT_EQ(net->forward(in).layers_run, 9);
  // Stop as soon as any token is confident: fewer layers run.
  MatcherConfig stop = c;
  stop.depth_confidence = 1e-6;
  MapGlueNet early(stop);
  early->eval();
  EXPECT_LT(early->forward(in).layers_run, 9);
  // Prune every point judged unmatchable: outputs still index the full keypoint sets.
  MatcherConfig prune = c;
  prune.width_confidence = 0.99;
  MapGlueNet pruned(prune);
  pruned->eval();
  // After layer 0 every token is confident and matchability ~ sigmoid(N(-4.6, ...)) makes about half
  // the points unmatchable; later layers are not confident (nothing more pruned).
  for (int l = 0; l < 8; ++l) {
    pruned->token_confidence[l]->as<TokenConfidence>()->token[0]->as<torch::nn::Linear>()->bias.fill_(l == 0 ? 10.0 : -10.0);
    pruned->log_assignment[l]->as<MatchAssignment>()->matchability->bias.fill_(-4.6);
    pruned->log_assignment[l]->as<MatchAssignment>()->matchability->weight.mul_(20.0);
  }
  const MatcherOutput out = pruned->forward(in);
  EXPECT_EQ(out.matches.matches0.size(1), 200);
  EXPECT_EQ(out.matches.matches1.size(1), 150);
  EXPECT_LT(out.descriptors0.size(1), 200);  // something was pruned
  EXPECT_GT(out.descriptors0.size(1), 0);
  const torch::Tensor m0 = out.matches.matches0[0];
  for (int64_t i = 0; i < 200; ++i) {
    const int64_t j = m0[i].item<int64_t>();
    if (j < 0) continue;
    ASSERT_LT(j, 150);
    EXPECT_EQ(out.matches.matches1[0][j].item<int64_t>(), i);  // mutual in the full index space
  }
}

TEST(Adaptive, EmptySetsGiveNoMatches) {
  MapGlueNet net(MatcherConfig{});
  net->eval();
  torch::NoGradGuard no_grad;
  MatcherInput in;
  in.keypoints0 = torch::zeros({1, 0, 2});
  in.keypoints1 = torch::rand({1, 5, 2});
  in.descriptors0 = torch::zeros({1, 0, 256});
  in.descriptors1 = torch::randn({1, 5, 256});
  in.image_size0 = in.image_size1 = torch::tensor({10.f, 10.f}).view({1, 2});
  const MatcherOutput out = net->forward(in);
  EXPECT_EQ(out.matches.matches0.size(1), 0);
  EXPECT_TRUE(torch::all(out.matches.matches1 == -1).item<bool>());
}

TEST(Batching, PaddedBatchEqualsSeparateRuns) {
  MatcherConfig c;
  c.n_layers = 3;
  MapGlueNet net = SeededNet(c, 5);
  torch::NoGradGuard no_grad;
  auto pair = [](int m, int n) {
    MatcherInput in = RandomInput(m, n, 300);
    in.semantic0 = torch::randn({1, m, 16});
    in.semantic1 = torch::randn({1, n, 16});
    return in;
  };
  const MatcherInput a = pair(20, 25), b = pair(30, 18);
  auto pad = [](const torch::Tensor& t, int64_t n) {
    return torch::cat({t, torch::zeros({1, n - t.size(1), t.size(2)})}, 1);
  };
  MatcherInput batch;
  batch.keypoints0 = torch::cat({pad(a.keypoints0, 30), b.keypoints0});
  batch.keypoints1 = torch::cat({a.keypoints1, pad(b.keypoints1, 25)});
  batch.descriptors0 = torch::cat({pad(a.descriptors0, 30), b.descriptors0});
  batch.descriptors1 = torch::cat({a.descriptors1, pad(b.descriptors1, 25)});
  batch.semantic0 = torch::cat({pad(a.semantic0, 30), b.semantic0});
  batch.semantic1 = torch::cat({a.semantic1, pad(b.semantic1, 25)});
  batch.image_size0 = batch.image_size1 = torch::tensor({300.f, 300.f, 300.f, 300.f}).view({2, 2});
  batch.valid0 = torch::arange(30).view({1, 30}) < torch::tensor({20, 30}).view({2, 1});
  batch.valid1 = torch::arange(25).view({1, 25}) < torch::tensor({25, 18}).view({2, 1});
  const MatcherOutput ob = net->forward(batch), oa = net->forward(a), obb = net->forward(b);
  EXPECT_FALSE(torch::isnan(ob.log_scores).any().item<bool>());
  EXPECT_LT((ob.descriptors0[0].slice(0, 0, 20) - oa.descriptors0[0]).abs().max().item<float>(), 1e-4);
  EXPECT_LT((ob.descriptors1[1].slice(0, 0, 18) - obb.descriptors1[0]).abs().max().item<float>(), 1e-4);
  const torch::Tensor la = ob.log_scores[0].slice(0, 0, 20).slice(1, 0, 25);
  EXPECT_LT((la - oa.log_scores[0]).abs().max().item<float>(), 1e-3);
}

}  // namespace
}  // namespace mapglue
