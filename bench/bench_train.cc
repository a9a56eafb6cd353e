// Seconds of one training step (4 matcher layers, 2 pairs per step) on synthetic map/aerial pairs.
// Arguments: image size, keypoints per image, conv1 frozen, dense descriptor loss weight, matcher
// weight (0: the backbone-only step, the baseline of the row above it). Row 2 is the shipped
// model's stage 2 (weights/fastmapglue.md). ./build/bench/bench_train
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "mapglue/core/runtime.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/io/image.h"
#include "mapglue/train/trainer.h"

namespace fs = std::filesystem;

namespace mapglue {
namespace {

void TrainStep(benchmark::State& state) {
  InitRuntime();
  const fs::path dir = fs::temp_directory_path() / "mapglue_bench_train";
  fs::remove_all(dir);
  fs::create_directories(dir / "map"), fs::create_directories(dir / "aerial");
  for (int i = 0; i < 4; ++i) {
    SceneOptions o;
    o.size = cv::Size(400, 400);
    o.seed = 100 + i;
    const SyntheticScene s = GenerateScene(o);
    SaveImage((dir / "map" / ("s" + std::to_string(i) + ".png")).string(), s.map);
    SaveImage((dir / "aerial" / ("s" + std::to_string(i) + ".png")).string(), s.aerial);
  }
  TrainConfig c = TrainConfig::FromJson(nlohmann::json::object());
  c.data.sources = {{"aligned:" + (dir / "map").string() + "," + (dir / "aerial").string(), 1, "1-4"}};
  c.data.size = static_cast<int>(state.range(0));
  c.model.matcher.n_layers = 4;
  c.keypoints = static_cast<int>(state.range(1));
  c.batch_size = 2;
  c.micro_batch = 2;
  c.freeze_conv1 = state.range(2) != 0;
  c.dense_descriptor_weight = static_cast<double>(state.range(3));
  c.matcher_weight = static_cast<double>(state.range(4));
  c.val_every = 0;
  Trainer trainer(c, (dir / "run").string(), false);
  for (auto _ : state) benchmark::DoNotOptimize(trainer.Step().loss);
  state.counters["pairs"] = c.batch_size;
}
BENCHMARK(TrainStep)
    ->Args({256, 512, 1, 0, 1})
    ->Args({256, 512, 0, 1, 1})
    ->Args({256, 512, 0, 1, 0})
    ->Args({320, 1024, 0, 0, 1})
    ->Unit(benchmark::kSecond)
    ->Iterations(3);

}  // namespace
}  // namespace mapglue

BENCHMARK_MAIN();
