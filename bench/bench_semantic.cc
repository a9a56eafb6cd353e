// Speed and memory of the semantic branch: MobileSAM's TinyViT encoder per image (the network
// always sees the padded 1024x1024 canvas), and the sampling of d_sem at 2048 keypoints. Weights
// are random (speed does not depend on their values).
//   ./build/bench/bench_semantic [--benchmark_filter=...]
#include <sys/resource.h>

#include <benchmark/benchmark.h>

#include <filesystem>
#include <random>
#include <torch/torch.h>

#include "bench_util.h"
#include "mapglue/core/runtime.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/semantic/semantic.h"
#include "mapglue/semantic/tiny_vit.h"

namespace mapglue {
namespace {

void BM_SemanticEncoder(benchmark::State& state) {
  InitRuntime();
  const Image image = bench::AerialScene({static_cast<int>(state.range(0)), static_cast<int>(state.range(0))});
  SemanticOptions o;
  o.weights = bench::RandomWeights<TinyViT>("tinyvit", "image_encoder.", /*half=*/true);
  SemanticEncoder encoder(o);
  encoder.Embed(image);  // warm-up: the first forward pays libtorch's one-off kernel and allocator setup
  double seconds = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(encoder.Embed(image));
    seconds += encoder.last_seconds();
  }
  state.counters["encoder_ms"] = 1e3 * seconds / static_cast<double>(state.iterations());
  state.counters["peak_MiB"] = bench::PeakMemoryMiB();
}

void BM_SampleSemantic(benchmark::State& state) {
  InitRuntime();
  std::mt19937 rng(0);
  std::uniform_real_distribution<float> u(0.0f, 511.0f);
  SemanticEmbedding e;
  std::vector<float> values(256 * 64 * 64);
  for (float& v : values) v = u(rng);
  e.dense = TensorData::FromFloat(values, {256, 64, 64});
  e.image_size = {512, 512};
  e.scale_x = e.scale_y = 2.0;
  std::vector<cv::Point2f> keypoints(static_cast<size_t>(state.range(0)));
  for (auto& p : keypoints) p = {u(rng), u(rng)};
  for (auto _ : state) benchmark::DoNotOptimize(SampleSemantic(e, keypoints));
  state.counters["peak_MiB"] = bench::PeakMemoryMiB();
}

BENCHMARK(BM_SemanticEncoder)->Arg(512)->Arg(1024)->Unit(benchmark::kMillisecond)->MinTime(3.0);
BENCHMARK(BM_SampleSemantic)->Arg(2048)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace mapglue

BENCHMARK_MAIN();
