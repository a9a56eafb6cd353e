// Internal to the Trainer's sources (trainer.cc, step_losses.cc, validation.cc, run_folder.cc):
// the trainer's state and the helpers they share. Includes libtorch.
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "mapglue/features/superpoint.h"
#include "mapglue/matcher/mapglue_net.h"
#include "mapglue/train/alike.h"
#include "mapglue/train/backbone.h"
#include "mapglue/train/data.h"
#include "mapglue/train/trainer.h"

namespace mapglue {

struct Trainer::Impl {
  TrainConfig config;
  std::string dir;
  torch::Device device{torch::kCPU};
  SuperPointNet sp;
  MapGlueNet matcher{nullptr};
  // The fine matching head; part of the run (checkpoints, exports) when `with_fine`: the fine
  // loss is on, or init_weights had one.
  FineNet fine{nullptr};
  bool with_fine = false;
  ALNet teacher{nullptr};                                // frozen, eval mode; null without config.teacher
  std::vector<torch::Tensor> sp_params, matcher_params;  // Adam's param groups 0 and 1
  std::unique_ptr<torch::optim::Adam> adam;
  std::unique_ptr<TrainData> data;
  std::unique_ptr<BatchQueue> queue;
  int64_t step = 0, saved_step = -1;
  bool bf16 = false;  // SuperPoint's convolutions under CPU autocast (config.precision)

  std::string Path(const char* name) const { return (std::filesystem::path(dir) / name).string(); }
  const FineNetImpl* ExportedFine() const { return with_fine ? fine.get() : nullptr; }

  // Loss of pairs [begin, end) of `batch`, scaled by (end - begin) / batch_size; stats accumulate
  // sums over pairs.
  torch::Tensor MicroLoss(const TrainBatch& batch, size_t begin, size_t end, StepStats* acc);
  // The matcher on a micro-batch: log P of every supervised layer (the last only without deep
  // supervision) and, with the confidence loss on, every layer's token confidences but the last's.
  struct MatcherRun {
    std::vector<torch::Tensor> log_p, confidence0, confidence1;
  };
  MatcherRun MatcherLayers(const ViewKeypoints& views, int64_t b, int64_t width, int64_t height);
  // The networks of a new run (seeded; config.init), on `device`; the teacher when configured.
  void InitNetworks();
  // Adam over the parameters that learn (config.init: freeze_conv1, trainable), SuperPoint's and
  // the matcher's in two groups.
  void InitOptimizer();
  void LoadCheckpoint(const std::string& path);
  // Whether every parameter that learns is finite (a divergent update is not).
  bool ParametersFinite() const {
    for (const auto* params : {&sp_params, &matcher_params})
      for (const auto& p : *params)
        if (!torch::isfinite(p).all().item<bool>()) return false;
    return true;
  }
};

namespace trainer_internal {

// Throws (abandoning the step, the validation pass or backward) once SIGINT/SIGTERM has arrived
// while Run's signal handlers are installed.
void StopPoint();

// Keeps the header and the rows whose first field (a step) is <= `step`.
void TruncateCsv(const std::string& path, int64_t step);

// Appends `line` to the CSV file `path`, writing `header` first when the file is new.
void AppendLine(const std::string& path, const std::string& header, const std::string& line);

// Writes a model file of the networks. `fine` (may be null): the fine matching head, exported
// under fine.
void ExportNets(const SuperPointNetImpl& sp, const MapGlueNetImpl& matcher, const FineNetImpl* fine,
                const ModelConfig& model, const std::string& path, bool half, const std::string& note);

}  // namespace trainer_internal
}  // namespace mapglue
