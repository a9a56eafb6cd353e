// The configuration of a training run (train/trainer.h), grouped by concern. Torch-free.
//
// JSON (config.json of a run folder, `mapglue train --config`): "model" and "data" are objects;
// every other key is flat at the top, so the nested C++ groups keep the keys that run folders and
// scripts/*.json have always used (`teacher_kind` is teacher.kind, `val_pairs` validation.pairs).
// Fields lists them (core/config_json.h).
//
// A default-constructed TrainConfig passes Check() but names no data (data.sources is empty, so a
// Trainer refuses it) and no validation set (validation.dataset ""); the application chooses where
// the data lies (the CLI: ../shared/data).
#pragma once

#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "mapglue/pipeline/model.h"
#include "mapglue/train/data.h"

namespace mapglue {

// Adam with warm-up, gradient accumulation and clipping.
struct OptimizerOptions {
  int64_t steps = 100000;  // optimiser steps
  int batch_size = 16;     // pairs per optimiser step (paper: 16)
  int micro_batch = 4;     // pairs per forward/backward (gradient accumulation)
  double lr = 1e-4;        // Adam (paper: 1e-4)
  // The matcher's learning rate is lr * matcher_lr_scale. Its input descriptors are unit vectors
  // (elements ~ d^-1/2), so a step of Adam moves its residual branches by a large fraction of them.
  double matcher_lr_scale = 1;
  int warmup_steps = 0;    // linear learning-rate warm-up
  // Cosine decay of the learning rate from lr to lr * decay_to over decay_steps optimiser steps,
  // from step decay_start on, and held at lr * decay_to after them (decay_steps 0: no decay). A
  // run at a constant lr and small batches ends on a noisy draw; the decay lets it settle.
  int64_t decay_start = 0;
  int64_t decay_steps = 0;
  double decay_to = 0.1;
  double grad_clip = 1.0;  // max gradient norm of each network, SuperPoint and matcher (<= 0: off)
  void Check() const;
  // The learning rate of (0-based) step `step`: the warm-up's ramp times the decay's factor.
  double LearningRate(int64_t step) const;
};

// The losses of a step (train/losses.h) and their weights.
struct LossWeights {
  double positive_threshold = 3;  // th_pos, px
  double negative_threshold = 6;  // th_neg, px
  double match_threshold = 0.1;   // tau of the FP/FN sets
  bool deep_supervision = true;   // the loss on every layer's head, averaged
  // Weight of the matcher's loss. 0 (with confidence 0) skips the matcher altogether: a
  // backbone-only stage in which the descriptor and detector losses train SuperPoint from scratch
  // (a random matcher's gradient is noise for the backbone), at about half the step time.
  double matcher = 1;
  // Weight of ConfidenceLoss (train/losses.h), which trains the matcher's token-confidence heads
  // for adaptive depth and width; needs deep_supervision. The heads see detached descriptors, so
  // it changes nothing else. With matcher 0 the matcher still runs (a heads-only stage). 0: off.
  double confidence = 0;
  bool matcher_trains_backbone = true;  // false: descriptors enter the matcher detached
  double detector = 0.5;                // auxiliary detector loss (DetectorLoss)
  double descriptor = 1;                // auxiliary: Eq. 13-14 on the dual softmax of the raw descriptors
  double descriptor_temperature = 0.1;  // of that dual softmax: sim = <d0, d1> / temperature
  // Auxiliary: DenseDescriptorLoss (train/loss.h) on the whole descriptor maps, every covisible cell
  // a query (several times the positives of the keypoint loss; same temperature). 0: off.
  double dense_descriptor = 0;
  // Auxiliary: RepeatabilityLoss (train/loss.h) on the detector's CellPositions (train/backbone.h)
  // of the two views, over windows of `repeatability_patch` px: a detector target that needs no
  // teacher and is the same across modalities. (On the 65-way probabilities themselves, about
  // 1/65 a pixel, the peakiness term is near 1 whatever the detector does, and a flat map wins.)
  // 0: off.
  double repeatability = 0;
  int repeatability_patch = 16;
  // FineMatchLoss (train/loss.h) on the fine matching head (FineNet, features/superpoint.h) at
  // the ground-truth positives; > 0 also makes the head learn (within `trainable`, as fine.*) and
  // puts it in the run's checkpoints and model files. 0: off (a head loaded with init_weights is
  // kept, frozen, and exported).
  double fine = 0;
  // Weight of FineMatchLoss's cross-entropy term (inside `fine`): the window's softmax against
  // the truth's pixel. 0: the distance term alone.
  double fine_cross_entropy = 0;
  void Check() const;
};

// How a new run's weights start and which of them learn.
struct InitOptions {
  // The matcher of a new run: "identity" (MapGlueNet::InitForTraining at descriptor_temperature:
  // every layer passes its input through, so the fresh matcher is the dual softmax of the
  // descriptors) or "random" (torch's default init).
  std::string matcher_init = "identity";
  // A model file (mapglue model or SuperPoint weights) that a new run starts from ("" = the
  // training inits). Its SuperPoint is always loaded; its matcher too when the file holds one
  // (`matcher.*`) and `matcher` is true (then matcher_init is not used; the shapes must match
  // model.matcher). Ignored on --resume, whose checkpoint holds every weight.
  std::string weights;
  bool matcher = true;
  bool freeze_conv1 = false;  // keep conv1a/conv1b at their initial weights (cheaper on a CPU)
  // Start the detector's choice of pixel within each cell afresh (ResetDetectorPositions,
  // train/backbone.h) while keeping which cells it picks: for a detector whose cells all peak at
  // one pixel, which saturates the softmax so that no loss can move it.
  bool reset_detector_positions = false;
  // When not empty, only the parameters whose model-file names start with one of these prefixes
  // learn (e.g. {"superpoint.convPa", "superpoint.convPb"}: the detector head alone); the rest
  // stay as initialised or loaded.
  std::vector<std::string> trainable;
  void Check() const;
};

// Warm start by distillation from a frozen ALIKE network (train/alike.h), off while `weights` is
// "". The teacher sees the same views as the student (their gray value in all three RGB channels),
// without gradient; its losses add to the others (loss.matcher 0: a backbone-only warm-start
// stage). Descriptors: SimilarityDistillationLoss (train/loss.h) over the cell descriptors of both
// views of a pair together (so the teacher's cross-view similarities are distilled too), the
// teacher's map sampled where SampleDescriptors reads each cell (CellPixels in
// features/superpoint.h, the positions of the dense loss too); at most `max_cells` cells per pair,
// evenly spaced. Detector: cross-entropy of SuperPoint's 65-way cell softmax against CellLabels of
// the teacher's score map (its NMS radius, threshold, the model's remove_borders), the mean over cells.
// With `cross_view`, the labels are those of CrossViewScores (train/loss.h): only keypoints the
// teacher finds in both views of the pair, within `cross_view_px`, and cells outside the other
// view are left out; without, each view's own keypoints (which across modalities need not repeat).
struct TeacherOptions {
  std::string weights;           // alike-{t,s,n,l}.pth (or .safetensors with its tensor names)
  std::string kind;              // alike-t/s/n/l; "": from the checkpoint's tensor shapes
  double descriptor_weight = 1;  // of the descriptor distillation loss
  double detector_weight = 1;    // of the detector distillation loss
  double temperature = 0.1;      // of both similarity softmaxes
  double threshold = 0.2;        // teacher score for a keypoint label (ALIKE's demo: 0.2)
  int nms_radius = 2;            // ALIKE's
  int max_cells = 2048;          // per pair
  bool cross_view = false;       // detector labels from keypoints that repeat across the pair
  int cross_view_px = 2;         // how far the other view's keypoint may be
  // Learn only where in a cell the keypoint lies: the cross-entropy over the 64 pixel channels at
  // the cells the teacher labels, the others (its dustbin cells) ignored, so which cells the
  // detector prefers is left as it was (with cross_view: cells the teacher finds in both views).
  bool positions_only = false;
  bool enabled() const { return !weights.empty(); }
  // Whether a distillation loss is on (a teacher with a weight > 0).
  bool distils() const { return enabled() && (descriptor_weight > 0 || detector_weight > 0); }
  void Check() const;
};

// Validation with the benchmark's AUC during a run.
struct ValidationOptions {
  int every = 200;      // steps (<= 0: never)
  std::string dataset;  // a dataset spec of OpenDataset; "" = no validation
  std::string pairs = "121-150";
  int repeats = 1;
  int keypoints = 1024;
  bool enabled() const { return every > 0 && !dataset.empty(); }
  void Check() const;
};

struct TrainConfig {
  ModelConfig model = ModelConfig::Named("fastmapglue");  // what is trained (the paper's size)
  DataOptions data;
  OptimizerOptions optimizer;
  int keypoints = 1024;  // per training image (SES on the current detector)
  LossWeights loss;
  InitOptions init;
  // SuperPoint's convolutions, forward and backward: "fp32", "bf16" (CPU autocast to bfloat16;
  // weights, optimizer state and everything after the two heads stay float32) or "auto" (bf16 on
  // CPUs with AMX or AVX512-BF16, fp32 elsewhere and on CUDA).
  std::string precision = "fp32";
  TeacherOptions teacher;
  ValidationOptions validation;
  uint64_t seed = 0;          // weights and data order
  int checkpoint_every = 50;  // steps
  bool export_half = true;    // model.safetensors in F16
  double max_seconds = 0;     // stop (with a checkpoint) after this much wall time (0: no limit)

  void Check() const;
  nlohmann::json ToJson() const;
  // Reads the keys present in `j` over `base` (a "model" object over ModelConfig's defaults, as a
  // model file's config is read), then checks the result; an unknown key or a value of the wrong
  // type is an Error naming the key.
  static TrainConfig FromJson(const nlohmann::json& j, const TrainConfig& base);
  static TrainConfig FromJson(const nlohmann::json& j);  // over TrainConfig()

  // The JSON key of every field (core/config_json.h); the keys are those run folders have used.
  template <class Self, class Visit>
  static void Fields(Self& self, Visit&& visit) {
    visit("model", self.model);
    visit("data", self.data);
    visit("steps", self.optimizer.steps);
    visit("batch_size", self.optimizer.batch_size);
    visit("micro_batch", self.optimizer.micro_batch);
    visit("lr", self.optimizer.lr);
    visit("matcher_lr_scale", self.optimizer.matcher_lr_scale);
    visit("warmup_steps", self.optimizer.warmup_steps);
    visit("decay_start", self.optimizer.decay_start);
    visit("decay_steps", self.optimizer.decay_steps);
    visit("decay_to", self.optimizer.decay_to);
    visit("grad_clip", self.optimizer.grad_clip);
    visit("keypoints", self.keypoints);
    visit("positive_threshold", self.loss.positive_threshold);
    visit("negative_threshold", self.loss.negative_threshold);
    visit("match_threshold", self.loss.match_threshold);
    visit("deep_supervision", self.loss.deep_supervision);
    visit("matcher_weight", self.loss.matcher);
    visit("matcher_trains_backbone", self.loss.matcher_trains_backbone);
    visit("confidence_weight", self.loss.confidence);
    visit("detector_weight", self.loss.detector);
    visit("descriptor_weight", self.loss.descriptor);
    visit("dense_descriptor_weight", self.loss.dense_descriptor);
    visit("repeatability_weight", self.loss.repeatability);
    visit("repeatability_patch", self.loss.repeatability_patch);
    visit("fine_weight", self.loss.fine);
    visit("fine_cross_entropy_weight", self.loss.fine_cross_entropy);
    visit("descriptor_temperature", self.loss.descriptor_temperature);
    visit("matcher_init", self.init.matcher_init);
    visit("init_weights", self.init.weights);
    visit("init_matcher", self.init.matcher);
    visit("freeze_conv1", self.init.freeze_conv1);
    visit("reset_detector_positions", self.init.reset_detector_positions);
    visit("trainable", self.init.trainable);
    visit("precision", self.precision);
    visit("teacher", self.teacher.weights);
    visit("teacher_kind", self.teacher.kind);
    visit("teacher_descriptor_weight", self.teacher.descriptor_weight);
    visit("teacher_detector_weight", self.teacher.detector_weight);
    visit("teacher_temperature", self.teacher.temperature);
    visit("teacher_threshold", self.teacher.threshold);
    visit("teacher_nms_radius", self.teacher.nms_radius);
    visit("teacher_max_cells", self.teacher.max_cells);
    visit("teacher_cross_view", self.teacher.cross_view);
    visit("teacher_cross_view_px", self.teacher.cross_view_px);
    visit("teacher_positions_only", self.teacher.positions_only);
    visit("seed", self.seed);
    visit("checkpoint_every", self.checkpoint_every);
    visit("val_every", self.validation.every);
    visit("val_dataset", self.validation.dataset);
    visit("val_pairs", self.validation.pairs);
    visit("val_repeats", self.validation.repeats);
    visit("val_keypoints", self.validation.keypoints);
    visit("export_half", self.export_half);
    visit("max_seconds", self.max_seconds);
  }
};

// The configuration of run folder `dir` (its config.json); Error naming the file when it is
// missing or bad.
TrainConfig ReadRunConfig(const std::string& dir);

}  // namespace mapglue
