// The trainer of the learned models (paper sections IV.E, V.A): SES keypoints on the current
// detector, descriptors sampled differentiably, the matcher, the loss of Eq. 13-14 (plus an
// auxiliary detector loss), Adam with gradient accumulation and clipping, validation with the
// benchmark's AUC, atomic checkpoints and exact resume. Torch-free header.
//
// Run folder: config.json (the resolved configuration), log.csv (one row per step; with a teacher
// two more columns, teacher_descriptor and teacher_detector), val.csv (one
// row per validation), checkpoint.pt (model + Adam state + step; data order is a function of the
// seed and the step), model.safetensors (the latest checkpoint exported as a model file).
#pragma once

#include <cstdint>
#include <memory>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "mapglue/pipeline/model.h"
#include "mapglue/train/data.h"

namespace mapglue {

struct TrainConfig {
  ModelConfig model;              // what is trained (default: fastmapglue at the paper's size)
  DataOptions data;               // sources default to ../shared/data (the layout beside the project)
  int64_t steps = 100000;         // optimiser steps
  int batch_size = 16;            // pairs per optimiser step (paper: 16)
  int micro_batch = 4;            // pairs per forward/backward (gradient accumulation)
  double lr = 1e-4;               // Adam (paper: 1e-4)
  // The matcher's learning rate is lr * matcher_lr_scale. Its input descriptors are unit vectors
  // (elements ~ d^-1/2), so a step of Adam moves its residual branches by a large fraction of them.
  double matcher_lr_scale = 1;
  int warmup_steps = 0;           // linear learning-rate warm-up
  double grad_clip = 1.0;         // max gradient norm of each network, SuperPoint and matcher (<= 0: off)
  int keypoints = 1024;           // per training image (SES on the current detector)
  double positive_threshold = 3;  // th_pos, px
  double negative_threshold = 6;  // th_neg, px
  double match_threshold = 0.1;   // tau of the FP/FN sets
  bool deep_supervision = true;   // the loss on every layer's head, averaged
  // Weight of the matcher's loss. 0 skips the matcher altogether: a backbone-only stage in which the
  // descriptor and detector losses train SuperPoint from scratch (a random matcher's gradient is
  // noise for the backbone), at about half the step time.
  double matcher_weight = 1;
  bool matcher_trains_backbone = true;  // false: descriptors enter the matcher detached
  double detector_weight = 0.5;         // auxiliary detector loss (see trainer.cc)
  double descriptor_weight = 1;         // auxiliary: Eq. 13-14 on the dual softmax of the raw descriptors
  double descriptor_temperature = 0.1;  // of that dual softmax: sim = <d0, d1> / temperature
  // Auxiliary: DenseDescriptorLoss (train/loss.h) on the whole descriptor maps, every covisible cell
  // a query (several times the positives of the keypoint loss; same temperature). 0: off.
  double dense_descriptor_weight = 0;
  // How a new run's matcher starts: "identity" (MapGlueNet::InitForTraining at
  // descriptor_temperature: every layer passes its input through, so the fresh matcher is the dual
  // softmax of the descriptors) or "random" (torch's default init).
  std::string matcher_init = "identity";
  // A model file (mapglue model or SuperPoint weights) that a new run starts from ("" = the
  // training inits). Its SuperPoint is always loaded; its matcher too when the file holds one
  // (`matcher.*`) and init_matcher is true (then matcher_init is not used; the shapes must match
  // model.matcher). Ignored on --resume, whose checkpoint holds every weight.
  std::string init_weights;
  bool init_matcher = true;
  bool freeze_conv1 = false;  // keep conv1a/conv1b at their initial weights (cheaper on a CPU)
  // When not empty, only the parameters whose model-file names start with one of these prefixes
  // learn (e.g. {"superpoint.convPa", "superpoint.convPb"}: the detector head alone); the rest
  // stay as initialised or loaded.
  std::vector<std::string> trainable;
  // SuperPoint's convolutions, forward and backward: "fp32", "bf16" (CPU autocast to bfloat16;
  // weights, optimizer state and everything after the two heads stay float32) or "auto" (bf16 on
  // CPUs with AMX or AVX512-BF16, fp32 elsewhere and on CUDA).
  std::string precision = "fp32";
  // Warm start by distillation from a frozen ALIKE network (train/alike.h), off while `teacher` is
  // "". The teacher sees the same views as the student (their gray value in all three RGB
  // channels), without gradient; its losses add to the others (matcher_weight 0: a backbone-only
  // warm-start stage). Descriptors: SimilarityDistillationLoss (train/loss.h) over the cell
  // descriptors of both views of a pair together (so the teacher's cross-view similarities are
  // distilled too), the teacher's map sampled where SampleDescriptors reads each cell (CellPixels in
  // features/superpoint.h, the positions of the dense loss too); at most
  // `teacher_max_cells` cells per pair, evenly spaced. Detector: cross-entropy of SuperPoint's
  // 65-way cell softmax against CellLabels of the teacher's score map (its NMS radius, threshold,
  // the model's remove_borders), the mean over cells.
  std::string teacher;                   // alike-{t,s,n,l}.pth (or .safetensors with its tensor names)
  std::string teacher_kind;              // alike-t/s/n/l; "": from the checkpoint's tensor shapes
  double teacher_descriptor_weight = 1;  // of the descriptor distillation loss
  double teacher_detector_weight = 1;    // of the detector distillation loss
  double teacher_temperature = 0.1;      // of both similarity softmaxes
  double teacher_threshold = 0.2;        // teacher score for a keypoint label (ALIKE's demo: 0.2)
  int teacher_nms_radius = 2;            // ALIKE's
  int teacher_max_cells = 2048;          // per pair
  uint64_t seed = 0;                     // weights and data order
  int checkpoint_every = 50;             // steps
  int val_every = 200;                   // steps (<= 0: never)
  std::string val_dataset = "srif:../shared/data/srif/Optical-Map";
  std::string val_pairs = "121-150";
  int val_repeats = 1;
  int val_keypoints = 1024;
  bool export_half = true;  // model.safetensors in F16
  double max_seconds = 0;   // stop (with a checkpoint) after this much wall time (0: no limit)
  void Check() const;
  nlohmann::json ToJson() const;
  // Reads the keys present over the defaults; an unknown key is an Error naming it.
  static TrainConfig FromJson(const nlohmann::json& j);
};

// Numbers of one optimiser step (means over its pairs; terms of the last layer).
struct StepStats {
  int64_t step = 0;                                     // 1-based index of the step just taken
  double loss = 0, pos = 0, neg = 0, fp = 0, fn = 0;    // the matcher's loss (last layer) and its terms
  double detector = 0, descriptor = 0, dense = 0;       // the auxiliary losses
  double teacher_descriptor = 0, teacher_detector = 0;  // the distillation losses (0 without a teacher)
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
  // Validation on config.val_dataset; appends to val.csv and returns one line of numbers.
  std::string Validate();
  // Steps until config.steps, max_seconds or SIGINT/SIGTERM, with checkpoints, validation and a
  // progress bar; a final checkpoint on exit.
  void Run();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Writes the checkpoint of run folder `run_dir` as a model file (superpoint.*, matcher.*, metadata).
void ExportCheckpoint(const std::string& run_dir, const std::string& model_path, bool half = true);

}  // namespace mapglue
