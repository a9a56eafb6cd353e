// Extraction speed of SES and SuperPoint (K = 2048) at 512x512 and 640x640 beside OpenCV SIFT on
// the same image, fp32 and bf16, with the share of SES's saliency map + adaptive NMS against the CNN, and the
// process's peak memory. Weights are random (speed does not depend on their values).
//   ./build/bench/bench_extract [--benchmark_filter=...]
#include <sys/resource.h>

#include <benchmark/benchmark.h>

#include <filesystem>
#include <torch/torch.h>

#include "bench_util.h"
#include "mapglue/core/runtime.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/features/classical.h"
#include "mapglue/features/superpoint.h"
#include "mapglue/features/superpoint_extractor.h"

namespace mapglue {
namespace {

void BM_SuperPoint(benchmark::State& state, bool ses, const char* precision) {
  InitRuntime();
  const Image image = bench::AerialScene({static_cast<int>(state.range(0)), static_cast<int>(state.range(0))});
  SuperPointOptions o;
  o.weights = bench::RandomWeights<SuperPointNet>("superpoint");
  o.keypoints.ses = ses;
  o.precision = precision;
  o.max_keypoints = 2048;
  SuperPointExtractor extractor(o);
  double cnn = 0, saliency = 0, select = 0;
  size_t keypoints = 0;
  for (auto _ : state) {
    keypoints = extractor.Extract(image).size();
    cnn += extractor.last_times().cnn;
    saliency += extractor.last_times().saliency;
    select += extractor.last_times().select;
  }
  const double n = static_cast<double>(state.iterations());
  state.counters["cnn_ms"] = 1e3 * cnn / n;
  state.counters["saliency_ms"] = 1e3 * saliency / n;
  state.counters["nms_select_ms"] = 1e3 * select / n;
  state.counters["post_over_cnn_%"] = 100.0 * (saliency + select) / cnn;
  state.counters["keypoints"] = static_cast<double>(keypoints);
  state.counters["peak_MiB"] = bench::PeakMemoryMiB();
}

void BM_Sift(benchmark::State& state) {
  InitRuntime();
  const Image image = bench::AerialScene({static_cast<int>(state.range(0)), static_cast<int>(state.range(0))});
  auto sift = MakeClassicalExtractor({});
  size_t keypoints = 0;
  for (auto _ : state) keypoints = sift->Extract(image).size();
  state.counters["keypoints"] = static_cast<double>(keypoints);
  state.counters["peak_MiB"] = bench::PeakMemoryMiB();
}

BENCHMARK(BM_Sift)->Arg(512)->Arg(640)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_SuperPoint, superpoint, false, "fp32")->Arg(512)->Arg(640)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_SuperPoint, ses, true, "fp32")->Arg(512)->Arg(640)->Unit(benchmark::kMillisecond);
// bf16 convolutions, channels-last (SuperPointOptions::precision; the models' "auto" on CPUs with
// AVX512-BF16 or AMX).
BENCHMARK_CAPTURE(BM_SuperPoint, ses_bf16, true, "bf16")->Arg(512)->Arg(640)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace mapglue

BENCHMARK_MAIN();
