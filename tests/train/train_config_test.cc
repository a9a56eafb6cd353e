// TrainConfig and the JSON mechanism every config shares (core/config_json.h): defaults that pass
// Check, errors that name the key, and the configuration files the project holds loading unchanged.
#include "mapglue/train/train_config.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/safetensors.h"
#include "mapglue/pipeline/model.h"
#include "mapglue_build_info.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace mapglue {
namespace {

using test::ReadJson;

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

// Runs `f` with the source tree as the working directory (the files' relative paths start there).
void InSourceDir(const std::function<void()>& f) {
  const fs::path old = fs::current_path();
  fs::current_path(MAPGLUE_SOURCE_DIR);
  try {
    f();
  } catch (...) {
    fs::current_path(old);
    throw;
  }
  fs::current_path(old);
}

TEST(TrainConfig, DefaultsRoundTripAndBadKeyIsAClearError) {
  const TrainConfig d = TrainConfig::FromJson(nlohmann::json::object());
  EXPECT_EQ(d.optimizer.batch_size, 16);
  EXPECT_DOUBLE_EQ(d.optimizer.lr, 1e-4);
  EXPECT_EQ(d.model.matcher.n_layers, 9);
  const TrainConfig again = TrainConfig::FromJson(d.ToJson());
  EXPECT_EQ(again.ToJson().dump(), d.ToJson().dump());
  try {
    TrainConfig::FromJson(nlohmann::json{{"learning_rate", 1}});
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("learning_rate"), std::string::npos) << e.what();
  }
  EXPECT_THROW(TrainConfig::FromJson(nlohmann::json{{"data", {{"sizes", 3}}}}), Error);
  EXPECT_THROW(TrainConfig::FromJson(nlohmann::json{{"micro_batch", 32}}), Error);
}

TEST(TrainConfig, TheLearningRateWarmsUpThenFallsByACosineAndHolds) {
  OptimizerOptions o;
  o.lr = 1e-4;
  o.warmup_steps = 10;
  EXPECT_DOUBLE_EQ(o.LearningRate(0), 1e-5);  // steps 0..9 ramp to lr
  EXPECT_DOUBLE_EQ(o.LearningRate(9), 1e-4);
  EXPECT_DOUBLE_EQ(o.LearningRate(5000), 1e-4);  // no decay by default
  o.decay_start = 100;
  o.decay_steps = 200;
  o.decay_to = 0.1;
  EXPECT_DOUBLE_EQ(o.LearningRate(99), 1e-4);
  EXPECT_DOUBLE_EQ(o.LearningRate(100), 1e-4);
  EXPECT_NEAR(o.LearningRate(200), 1e-4 * (0.1 + 0.9 * 0.5), 1e-15);  // half way: the cosine's mean
  EXPECT_NEAR(o.LearningRate(150), 1e-4 * (0.1 + 0.9 * 0.5 * (1 + std::cos(M_PI / 4))), 1e-15);
  EXPECT_NEAR(o.LearningRate(300), 1e-5, 1e-15);
  EXPECT_NEAR(o.LearningRate(100000), 1e-5, 1e-15);  // held at the floor
  for (int64_t step = 100; step < 300; ++step) EXPECT_LT(o.LearningRate(step + 1), o.LearningRate(step)) << step;
  // A decay inside the warm-up multiplies its ramp.
  o.decay_start = 0;
  EXPECT_LT(o.LearningRate(5), 6e-5);
  EXPECT_NO_THROW(o.Check());
  const auto error = [](const nlohmann::json& j) { return ErrorOf([&] { TrainConfig::FromJson(j); }); };
  EXPECT_NE(error({{"decay_to", 0.0}}).find("decay_to"), std::string::npos);
  EXPECT_NE(error({{"decay_to", 1.5}}).find("decay_to"), std::string::npos);
  EXPECT_NE(error({{"decay_steps", -1}}).find("decay_steps"), std::string::npos);
  const TrainConfig read = TrainConfig::FromJson({{"decay_start", 4000}, {"decay_steps", 1000}, {"decay_to", 0.2}});
  EXPECT_EQ(read.optimizer.decay_start, 4000);
  EXPECT_EQ(read.optimizer.decay_steps, 1000);
  EXPECT_DOUBLE_EQ(read.optimizer.decay_to, 0.2);
  EXPECT_EQ(read.ToJson().at("decay_to"), 0.2);
}

TEST(TrainConfig, DefaultConstructedPassesItsCheckAndNamesNoData) {
  const TrainConfig c;
  EXPECT_NO_THROW(c.Check());
  EXPECT_TRUE(c.data.sources.empty());
  EXPECT_TRUE(c.validation.dataset.empty());
  EXPECT_FALSE(c.validation.enabled());
  EXPECT_EQ(c.model.ToJson(), ModelConfig::Named("fastmapglue").ToJson());
  EXPECT_EQ(TrainConfig::FromJson(nlohmann::json::object()).ToJson(), c.ToJson());
  EXPECT_EQ(c.ToJson().dump().find("shared/data"), std::string::npos);
}

TEST(TrainConfig, NestedGroupsKeepTheirFlatKeys) {
  TrainConfig c;
  c.teacher.kind = "alike-t";
  c.validation.pairs = "1-3";
  c.optimizer.batch_size = 8;
  c.loss.matcher = 0.5;
  c.init.trainable = {"superpoint.convPa"};
  const nlohmann::json j = c.ToJson();
  EXPECT_EQ(j.at("teacher_kind"), "alike-t");
  EXPECT_EQ(j.at("val_pairs"), "1-3");
  EXPECT_EQ(j.at("batch_size"), 8);
  EXPECT_EQ(j.at("matcher_weight"), 0.5);
  EXPECT_EQ(j.at("trainable"), nlohmann::json::array({"superpoint.convPa"}));
  const TrainConfig back = TrainConfig::FromJson(j);
  EXPECT_EQ(back.teacher.kind, "alike-t");
  EXPECT_EQ(back.validation.pairs, "1-3");
  EXPECT_EQ(back.ToJson(), j);
}

TEST(ConfigJson, UnknownKeysAndWrongTypesNameTheKey) {
  std::string e = ErrorOf([] { TrainConfig::FromJson({{"data", {{"size", "big"}}}}); });
  EXPECT_NE(e.find("data.size"), std::string::npos) << e;
  EXPECT_NE(e.find("an integer"), std::string::npos) << e;
  e = ErrorOf([] { TrainConfig::FromJson({{"model", {{"matcher", {{"n_layer", 3}}}}}}); });
  EXPECT_NE(e.find("model.matcher.n_layer"), std::string::npos) << e;
  e = ErrorOf([] { TrainConfig::FromJson({{"data", {{"sources", {{{"spec", "a"}, {"weigth", 1}}}}}}}); });
  EXPECT_NE(e.find("data.sources[].weigth"), std::string::npos) << e;
  e = ErrorOf([] { MatcherConfig::FromJson({{"intra_graph", 3}}); });
  EXPECT_NE(e.find("intra_graph"), std::string::npos) << e;
  e = ErrorOf([] { ModelConfig::FromJson({{"keypoints", {{"ses", true}, {"radius", 2}}}}); });
  EXPECT_NE(e.find("keypoints.radius"), std::string::npos) << e;
  e = ErrorOf([] { TrainConfig::FromJson(nlohmann::json::array()); });
  EXPECT_NE(e.find("JSON object"), std::string::npos) << e;
}

TEST(ConfigJson, IntegersMustBeWholeAndInRangeAndModelNamesKnown) {
  std::string e = ErrorOf([] { TrainConfig::FromJson({{"steps", 2.5}}); });
  EXPECT_NE(e.find("'steps' must be an integer, not 2.5"), std::string::npos) << e;
  e = ErrorOf([] { TrainConfig::FromJson({{"data", {{"workers", 1e12}}}}); });
  EXPECT_NE(e.find("data.workers"), std::string::npos) << e;
  EXPECT_NE(e.find("out of range"), std::string::npos) << e;
  e = ErrorOf([] { TrainConfig::FromJson({{"seed", -1}}); });  // unsigned
  EXPECT_NE(e.find("'seed' = -1 is out of range"), std::string::npos) << e;
  e = ErrorOf([] { TrainConfig::FromJson({{"steps", "10"}}); });
  EXPECT_NE(e.find("'steps' must be an integer, not string"), std::string::npos) << e;
  EXPECT_EQ(TrainConfig::FromJson({{"steps", 20.0}}).optimizer.steps, 20);  // a whole float is a whole number
  e = ErrorOf([] { TrainConfig::FromJson({{"model", {{"name", "foo"}}}}); });
  EXPECT_NE(e.find("unknown model.name 'foo' (known: fastmapglue, mapglue"), std::string::npos) << e;
  e = ErrorOf([] { TrainConfig::FromJson({{"model", {{"fine_temperature", 0.0}}}}); });
  EXPECT_NE(e.find("model.fine_temperature must be > 0"), std::string::npos) << e;
}

TEST(ConfigJson, AGivenModelIsReadOverModelConfigDefaults) {
  // As a model file's config: keys the object lacks take ModelConfig's defaults, not fastmapglue's.
  const TrainConfig c = TrainConfig::FromJson({{"model", {{"name", "fastmapglue"}}}});
  EXPECT_EQ(c.model.ToJson(), ModelConfig::FromJson({{"name", "fastmapglue"}}).ToJson());
}

TEST(ConfigJson, TheProjectsConfigFilesLoadUnchanged) {
  if (!fs::exists(fs::path(MAPGLUE_SOURCE_DIR) / "weights" / "fastmapglue.safetensors"))
    GTEST_SKIP() << "weights/fastmapglue.safetensors is absent; skipped";
  InSourceDir([] {
    // Every key of a file has its value in what it reads as, inside arrays too (merge_patch would replace a
    // whole array: a file's data.sources lacks the keys added to DataSource since it was written;
    // the shipped weights' metadata lacks the ModelConfig keys added since).
    std::function<void(const nlohmann::json&, const nlohmann::json&, const std::string&)> contained =
        [&](const nlohmann::json& f, const nlohmann::json& o, const std::string& path) {
          if (f.is_object() && o.is_object()) {
            for (auto it = f.begin(); it != f.end(); ++it) {
              ASSERT_TRUE(o.contains(it.key())) << path << it.key();
              contained(it.value(), o.at(it.key()), path + it.key() + ".");
            }
          } else if (f.is_array() && o.is_array() && f.size() == o.size()) {
            for (size_t i = 0; i < f.size(); ++i) contained(f[i], o[i], path + std::to_string(i) + ".");
          } else {
            EXPECT_EQ(f, o) << path;
          }
        };
    // The model config in the shipped weights' metadata: every key read back with its value, and
    // what it writes reads back to the letter.
    const SafeTensors weights = ReadSafetensors("weights/fastmapglue.safetensors");
    const nlohmann::json meta = nlohmann::json::parse(weights.metadata.at("mapglue_config"));
    const nlohmann::json model = ReadModelConfig(weights).ToJson();
    contained(meta, model, "weights: ");
    EXPECT_EQ(ModelConfig::FromJson(model).ToJson(), model);
    for (const char* file :
         {"scripts/campaign.json", "scripts/repeatable-stage.json", "scripts/fine-stage.json",
          "scripts/fine-centred-stage.json", "scripts/joint-stage.json", "weights/fastmapglue.train.json"}) {
      if (!fs::exists(file)) continue;
      const nlohmann::json j = ReadJson(file);
      // Skipped when a file it names (its teacher, its initial weights) is absent.
      auto absent = [&](const char* key) {
        const std::string path = j.value(key, std::string());
        return !path.empty() && !fs::exists(path);
      };
      if (absent("teacher") || absent("init_weights")) continue;
      const nlohmann::json out = TrainConfig::FromJson(j).ToJson();
      contained(j, out, std::string(file) + ": ");
      EXPECT_EQ(TrainConfig::FromJson(out).ToJson(), out) << file;
    }
  });
}

}  // namespace
}  // namespace mapglue
