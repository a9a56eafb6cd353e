// Speed of the synthetic scene generator (layout, map and aerial renderings) at the sizes the tests,
// the CLI's `synth` and the annotation benchmark use. It was a wall-clock unit test
// (Synthetic.RendersQuickly: 640 x 480 under 2 s, typically ~0.05 s); timings belong here.
//   ./build/bench/bench_synthetic [--benchmark_filter=...]
#include <benchmark/benchmark.h>

#include "mapglue/data/synthetic.h"

namespace mapglue {
namespace {

void BM_GenerateScene(benchmark::State& state) {
  SceneOptions o;
  o.size = {static_cast<int>(state.range(0)), static_cast<int>(state.range(1))};
  o.seed = 9;
  for (auto _ : state) {
    SyntheticScene scene = GenerateScene(o);
    benchmark::DoNotOptimize(scene);
  }
}

BENCHMARK(BM_GenerateScene)->Args({640, 480})->Args({1024, 1024})->Args({2048, 2048})->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace mapglue

BENCHMARK_MAIN();
