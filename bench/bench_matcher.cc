// Speed of the matcher network alone at 512, 1024 and 2048 keypoints per image (random weights
// and inputs on a 640 px image), for the configurations of the paper, plus a dense-attention
// baseline in the same run. ./build/bench/bench_matcher
#include <benchmark/benchmark.h>

#include <torch/torch.h>

#include "mapglue/core/runtime.h"
#include "mapglue/matcher/mapglue_net.h"

namespace mapglue {
namespace {

MatcherInput RandomInput(int n, bool semantic) {
  torch::manual_seed(0);
  MatcherInput in;
  in.keypoints0 = torch::rand({1, n, 2}) * 640;
  in.keypoints1 = torch::rand({1, n, 2}) * 640;
  in.descriptors0 = torch::nn::functional::normalize(torch::randn({1, n, 256}),
                                                     torch::nn::functional::NormalizeFuncOptions().dim(-1));
  in.descriptors1 = torch::nn::functional::normalize(torch::randn({1, n, 256}),
                                                     torch::nn::functional::NormalizeFuncOptions().dim(-1));
  in.image_size0 = in.image_size1 = torch::tensor({640.f, 640.f}).view({1, 2});
  if (semantic) {
    in.semantic0 = torch::randn({1, n, 256});
    in.semantic1 = torch::randn({1, n, 256});
  }
  return in;
}

void Run(benchmark::State& state, MatcherConfig config, bool semantic, bool bf16) {
  InitRuntime();
  torch::NoGradGuard no_grad;
  MapGlueNet net(config);
  net->eval();
  net->SetBFloat16(bf16);
  const MatcherInput in = RandomInput(static_cast<int>(state.range(0)), semantic);
  int layers = 0;
  for (auto _ : state) layers = net->forward(in).layers_run;
  state.counters["layers"] = layers;
}

MatcherConfig Dense() {
  MatcherConfig c;
  c.intra_graph = false;
  c.semantic_graph = false;
  return c;
}
MatcherConfig Fast() { return MatcherConfig{}; }  // intra graph on (semantic graph when semantics given)

#define MAPGLUE_MATCHER_BENCH(name, config, semantic, bf16) \
  BENCHMARK_CAPTURE(Run, name, config, semantic, bf16)->Arg(512)->Arg(1024)->Arg(2048)->Unit(benchmark::kMillisecond)
MAPGLUE_MATCHER_BENCH(dense_fp32, Dense(), false, false);
MAPGLUE_MATCHER_BENCH(fastmapglue_fp32, Fast(), false, false);
MAPGLUE_MATCHER_BENCH(mapglue_fp32, Fast(), true, false);
MAPGLUE_MATCHER_BENCH(dense_bf16, Dense(), false, true);
MAPGLUE_MATCHER_BENCH(fastmapglue_bf16, Fast(), false, true);
MAPGLUE_MATCHER_BENCH(mapglue_bf16, Fast(), true, true);

}  // namespace
}  // namespace mapglue

BENCHMARK_MAIN();
