// Seconds of one training step (4 matcher layers, 2 pairs per step) on synthetic map/aerial pairs.
// Arguments: image size, keypoints per image, conv1 frozen, dense descriptor loss weight, matcher
// weight (0: the backbone-only step, the baseline of the row above it), bf16 convolutions (1) or
// fp32 (0), ALIKE-t teacher detector loss (1, when ../shared/weights/alike is there) or none (0).
// Last argument: a descriptor-and-matcher stage (1: only the descriptor head and the matcher
// learn, the confidence loss on; the detector-first experiment of docs/training.md) or everything
// learns (0).
// Row 2 is the shipped model's stage 2 (weights/fastmapglue.md); rows 6-7 are a step with
// everything learning and the ALIKE detector loss, in fp32 and bf16, row 8 the
// descriptor-and-matcher stage in bf16. ./build/bench/bench_train
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "mapglue/core/runtime.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/io/image.h"
#include "mapglue/train/trainer.h"
#include "mapglue_build_info.h"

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
  c.optimizer.batch_size = 2;
  c.optimizer.micro_batch = 2;
  c.init.freeze_conv1 = state.range(2) != 0;
  c.loss.dense_descriptor = static_cast<double>(state.range(3));
  c.loss.matcher = static_cast<double>(state.range(4));
  c.validation.every = 0;
  c.precision = state.range(5) != 0 ? "bf16" : "fp32";
  const std::string teacher = std::string(MAPGLUE_SHARED_DIR) + "/weights/alike/alike-t.pth";
  if (state.range(6) != 0) {
    if (!fs::exists(teacher)) return state.SkipWithError("the ALIKE teacher is absent");
    c.teacher.weights = teacher, c.teacher.descriptor_weight = 0, c.teacher.detector_weight = 0.25;
  }
  if (state.range(7) != 0) {
    c.init.trainable = {"superpoint.convDa", "superpoint.convDb", "matcher."};
    c.loss.detector = 0, c.loss.confidence = 1;
  }
  Trainer trainer(c, (dir / "run").string(), false);
  for (auto _ : state) benchmark::DoNotOptimize(trainer.Step().loss);
  state.counters["pairs"] = c.optimizer.batch_size;
}
BENCHMARK(TrainStep)
    ->Args({256, 512, 1, 0, 1, 0, 0, 0})
    ->Args({256, 512, 0, 1, 1, 0, 0, 0})
    ->Args({256, 512, 0, 1, 0, 0, 0, 0})
    ->Args({320, 1024, 0, 0, 1, 0, 0, 0})
    ->Args({256, 512, 0, 1, 1, 1, 0, 0})
    ->Args({256, 512, 0, 1, 1, 0, 1, 0})
    ->Args({256, 512, 0, 1, 1, 1, 1, 0})
    ->Args({256, 512, 0, 1, 1, 1, 0, 1})
    ->Unit(benchmark::kSecond)
    ->Iterations(3);

}  // namespace
}  // namespace mapglue

BENCHMARK_MAIN();
