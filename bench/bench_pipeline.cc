// The whole `match` of a 640 x 480 pair at 1024 keypoints: FastMapGlue and MapGlue (random
// weights: speed does not depend on their values) beside SIFT in the same run, with the time of
// each stage and MapGlue's share spent in MobileSAM's encoder; FastMapGlue also with a fine
// matching head (fine.* in its file, as the shipped model), whose map is made during extraction
// and whose per-match correlation is in the time of the whole. ./build/bench/bench_pipeline
#include <benchmark/benchmark.h>

#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <torch/torch.h>

#include "bench_util.h"
#include "mapglue/core/runtime.h"
#include "mapglue/core/safetensors.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/features/superpoint.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/pipeline/model.h"
#include "mapglue/pipeline/pipeline.h"
#include "mapglue/semantic/tiny_vit.h"

namespace mapglue {
namespace {

// A model file of `name` with random weights; with a random fine matching head when `fine`.
const std::string& ModelFile(const std::string& name, bool fine = false) {
  static std::map<std::string, std::string> files;
  auto& path = files[name + (fine ? "+fine" : "")];
  if (path.empty()) {
    path = bench::TempPath(name + (fine ? "-fine" : "") + ".safetensors");
    WriteInitialModel(path, ModelConfig::Named(name), 0);
    if (fine) {
      SafeTensors file = ReadSafetensors(path);
      torch::manual_seed(0);
      FineNet head;
      head->InitForTraining();
      SaveStateDict(*head, &file, "fine.");
      WriteSafetensors(path, file);
    }
  }
  return path;
}

std::pair<Image, Image> Pair() {
  SceneOptions o;
  o.size = {640, 480};
  const SyntheticScene s = GenerateScene(o);
  std::mt19937_64 rng(1);
  const auto t = SampleTransform(RangesFor(Difficulty::kNormal), o.size, rng);
  cv::Mat warped;
  cv::warpPerspective(s.aerial, warped, cv::Mat(t.H), o.size);
  return {ImageFromRgb(warped), ImageFromRgb(s.map)};
}

void BM_Match(benchmark::State& state, const std::string& name, const std::string& precision, bool fine = false) {
  InitRuntime();
  MethodOptions options;
  options.max_keypoints = 1024;
  options.precision = precision;
  if (name != "sift") options.weights = ModelFile(name, fine);
  if (name == "mapglue") options.semantic_weights = bench::RandomWeights<TinyViT>("tinyvit", "image_encoder.", true);
  auto method = MakeMethod(name, options);
  const auto [image0, image1] = Pair();
  MatchPair(*method, image0, image1);  // warm-up (first-call allocations)
  StageTimes sum;
  for (auto _ : state) {
    const StageTimes t = MatchPair(*method, image0, image1).times;
    sum.extract0 += t.extract0, sum.extract1 += t.extract1, sum.match += t.match, sum.estimate += t.estimate;
  }
  const double n = static_cast<double>(state.iterations());
  state.counters["extract_ms"] = 1e3 * (sum.extract0 + sum.extract1) / n;
  state.counters["match_ms"] = 1e3 * sum.match / n;
  state.counters["estimate_ms"] = 1e3 * sum.estimate / n;
  state.counters["peak_MiB"] = bench::PeakMemoryMiB();  // of the process so far (the runs go in order)
}

BENCHMARK_CAPTURE(BM_Match, sift, std::string("sift"), std::string("fp32"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Match, fastmapglue_fp32, std::string("fastmapglue"), std::string("fp32"))
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Match, fastmapglue_auto, std::string("fastmapglue"), std::string("auto"))
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Match, fastmapglue_fine_fp32, std::string("fastmapglue"), std::string("fp32"), true)
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Match, fastmapglue_fine_auto, std::string("fastmapglue"), std::string("auto"), true)
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Match, mapglue_auto, std::string("mapglue"), std::string("auto"))->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace mapglue

BENCHMARK_MAIN();
