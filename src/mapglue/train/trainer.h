// The trainer of the learned models (paper sections IV.E, V.A): SES keypoints on the current
// detector, descriptors sampled differentiably, the matcher, the loss of Eq. 13-14 (plus an
// auxiliary detector loss), Adam with gradient accumulation and clipping, validation with the
// benchmark's AUC, atomic checkpoints and exact resume. Torch-free header.
//
// Run folder: config.json (the resolved configuration), log.csv (one row per step; with a teacher
// two more columns, teacher_descriptor and teacher_detector; with confidence_weight > 0 one more,
// confidence; with fine_weight > 0 two more, fine and fine_px), val.csv (one
// row per validation), checkpoint.pt (model + Adam state + step; data order is a function of the
// seed and the step), model.safetensors (the latest checkpoint exported as a model file).
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "mapglue/train/train_config.h"

namespace mapglue {

// Numbers of one optimiser step (means over its pairs; terms of the last layer).
struct StepStats {
  int64_t step = 0;                                     // 1-based index of the step just taken
  double loss = 0, pos = 0, neg = 0, fp = 0, fn = 0;    // the matcher's loss (last layer) and its terms
  double detector = 0, descriptor = 0, dense = 0;       // the auxiliary losses
  double teacher_descriptor = 0, teacher_detector = 0;  // the distillation losses (0 without a teacher)
  double confidence = 0;                                // ConfidenceLoss (0 when off)
  double repeatability = 0;                             // RepeatabilityLoss (0 when off)
  double fine = 0, fine_px = 0;                         // FineMatchLoss and its mean miss (px; 0 when off)
  double positives = 0;                                 // GT positives per pair
  double grad_norm = 0, seconds = 0, lr = 0;
};

class Trainer {
 public:
  // A new run in `out_dir` (created; config.json written), or with `resume` the run there continued
  // from its checkpoint (its config.json is used; `config` is then ignored).
  Trainer(const TrainConfig& config, const std::string& out_dir, bool resume, const std::string& device = "cpu");
  ~Trainer();

  const TrainConfig& config() const;
  int64_t step() const;  // optimiser steps done
  // One optimiser step on the batch of the next step; appends to log.csv.
  StepStats Step();
  // The loss (no update) on the batch of step index `step` (0-based), e.g. to compare weights.
  double LossOn(int64_t step);
  void SaveCheckpoint();
  // Validation on config.validation.dataset; appends to val.csv and returns one line of numbers.
  std::string Validate();
  // Steps until config.optimizer.steps, max_seconds or SIGINT/SIGTERM, with checkpoints, validation and a
  // progress bar; a final checkpoint on exit.
  void Run();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Writes the checkpoint of run folder `run_dir` as a model file (superpoint.*, matcher.*, metadata).
void ExportCheckpoint(const std::string& run_dir, const std::string& model_path, bool half = true);

}  // namespace mapglue
