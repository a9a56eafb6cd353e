#include "mapglue/train/train_config.h"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "mapglue/core/config_json.h"
#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/train/alike.h"
#include "mapglue/train/ground_truth.h"
#include "mapglue/train/loss.h"

namespace fs = std::filesystem;

namespace mapglue {

void OptimizerOptions::Check() const {
  Require(steps > 0, "train: steps must be > 0");
  Require(batch_size >= 1 && micro_batch >= 1 && micro_batch <= batch_size,
          "train: need 1 <= micro_batch <= batch_size, got ", micro_batch, " and ", batch_size);
  Require(lr > 0 && warmup_steps >= 0, "train: lr must be > 0 and warmup_steps >= 0");
  Require(matcher_lr_scale > 0, "train: matcher_lr_scale must be > 0");
  Require(decay_start >= 0 && decay_steps >= 0, "train: decay_start and decay_steps must be >= 0");
  Require(decay_to > 0 && decay_to <= 1, "train: decay_to must be in (0, 1], got ", decay_to);
}

double OptimizerOptions::LearningRate(int64_t step) const {
  double factor = warmup_steps > 0 ? std::min(1.0, static_cast<double>(step + 1) / warmup_steps) : 1.0;
  if (decay_steps > 0 && step >= decay_start) {
    const double t = std::min(1.0, static_cast<double>(step - decay_start) / decay_steps);
    factor *= decay_to + (1 - decay_to) * 0.5 * (1 + std::cos(M_PI * t));
  }
  return lr * factor;
}

void LossWeights::Check() const {
  GroundTruthOptions{positive_threshold, negative_threshold}.Check();
  LossOptions{match_threshold}.Check();
  Require(matcher >= 0, "train: matcher_weight must be >= 0");
  Require(confidence >= 0, "train: confidence_weight must be >= 0");
  Require(confidence == 0 || deep_supervision,
          "train: confidence_weight needs deep_supervision (every layer's matches are its targets)");
  Require(dense_descriptor >= 0, "train: dense_descriptor_weight must be >= 0");
  Require(repeatability >= 0, "train: repeatability_weight must be >= 0");
  Require(fine >= 0, "train: fine_weight must be >= 0");
  Require(fine_cross_entropy >= 0, "train: fine_cross_entropy_weight must be >= 0");
  Require(repeatability_patch >= 2 && repeatability_patch % 2 == 0 && repeatability_patch <= 64,
          "train: repeatability_patch must be even and in [2, 64], got ", repeatability_patch);
  Require(detector >= 0, "train: detector_weight must be >= 0");
  Require(descriptor >= 0 && descriptor_temperature > 0,
          "train: descriptor_weight must be >= 0 and descriptor_temperature > 0");
}

void InitOptions::Check() const {
  Require(matcher_init == "identity" || matcher_init == "random",
          "train: matcher_init must be identity or random, not '", matcher_init, "'");
  Require(weights.empty() || fs::is_regular_file(weights), "train: init_weights ", weights, " does not exist");
}

void TeacherOptions::Check() const {
  if (!enabled()) return;
  Require(fs::is_regular_file(weights), "train: teacher ", weights, " does not exist");
  if (!kind.empty()) AlikeConfig::Named(kind);
  Require(descriptor_weight >= 0 && detector_weight >= 0 && distils(),
          "train: teacher_descriptor_weight and teacher_detector_weight must be >= 0, not both 0");
  Require(temperature > 0, "train: teacher_temperature must be > 0");
  Require(threshold >= 0 && threshold < 1, "train: teacher_threshold must be in [0, 1)");
  Require(nms_radius >= 0, "train: teacher_nms_radius must be >= 0");
  Require(max_cells >= 2, "train: teacher_max_cells must be >= 2");
  Require(cross_view_px >= 0 && cross_view_px <= 8, "train: teacher_cross_view_px must be in [0, 8], got ",
          cross_view_px);
}

void ValidationOptions::Check() const {
  Require(every <= 0 || (repeats >= 1 && keypoints >= 8),
          "train: validation needs val_repeats >= 1, val_keypoints >= 8");
}

void TrainConfig::Check() const {
  model.Check();
  data.Check();
  Require(!model.semantic, "train: semantic models (MobileSAM) are not trainable here yet; use fastmapglue");
  Require(!model.matcher.lightglue_head, "train: the loss of Eq. 13-14 needs the MapGlue head (lightglue_head false)");
  optimizer.Check();
  Require(keypoints >= 8, "train: keypoints must be >= 8");
  loss.Check();
  init.Check();
  Require(precision == "fp32" || precision == "bf16" || precision == "auto",
          "train: precision must be fp32, bf16 or auto, not '", precision, "'");
  teacher.Check();
  Require(
      loss.matcher > 0 || loss.confidence > 0 || loss.descriptor > 0 || loss.detector > 0 || loss.dense_descriptor > 0 ||
          loss.repeatability > 0 || loss.fine > 0 || teacher.distils(),
      "train: every loss weight is 0");
  validation.Check();
  Require(checkpoint_every >= 1, "train: checkpoint_every must be >= 1");
  Require(max_seconds >= 0, "train: max_seconds must be >= 0");
}

nlohmann::json TrainConfig::ToJson() const {
  return ConfigToJson(*this);
}

TrainConfig TrainConfig::FromJson(const nlohmann::json& j, const TrainConfig& base) {
  TrainConfig c = base;
  if (j.is_object() && j.contains("model")) c.model = ModelConfig();
  return CheckedConfigFromJson(j, "train config", c);
}

TrainConfig TrainConfig::FromJson(const nlohmann::json& j) {
  return FromJson(j, TrainConfig());
}

TrainConfig ReadRunConfig(const std::string& dir) {
  const std::string path = (fs::path(dir) / "config.json").string();
  Require(fs::exists(path), "train: ", path, " does not exist (not a run folder?)");
  const std::vector<char> bytes = ReadFileBytes(path);
  try {
    return TrainConfig::FromJson(nlohmann::json::parse(bytes.begin(), bytes.end()));
  } catch (const nlohmann::json::exception& e) {
    Fail(path, ": ", e.what());
  } catch (const Error& e) {
    Fail(path, ": ", e.what());
  }
}

}  // namespace mapglue
