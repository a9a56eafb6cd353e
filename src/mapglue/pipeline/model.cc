#include <torch/torch.h>

#include "mapglue/pipeline/model.h"

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/search_dirs.h"
#include "mapglue_build_info.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/features/superpoint.h"
#include "mapglue/matcher/learned_matcher.h"
#include "mapglue/matcher/mapglue_net.h"
#include "mapglue/matcher/nearest_neighbour.h"
#include "mapglue/semantic/semantic.h"

namespace fs = std::filesystem;

namespace mapglue {

namespace {

// Keypoints and structural descriptors from one extractor, semantic descriptors (d_sem) from
// MobileSAM's encoder sampled at the same keypoints.
class SemanticExtractor : public Extractor {
 public:
  SemanticExtractor(std::unique_ptr<Extractor> keypoints, const SemanticOptions& options)
      : keypoints_(std::move(keypoints)), encoder_(options) {}
  std::string Name() const override { return keypoints_->Name() + "+mobilesam"; }
  Features Extract(const Image& image) override {
    Features f = keypoints_->Extract(image);
    encoder_.Describe(image, &f);
    return f;
  }

 private:
  std::unique_ptr<Extractor> keypoints_;
  SemanticEncoder encoder_;
};

}  // namespace

void ModelConfig::Check() const {
  keypoints.Check();
  matcher.Check();
  Require(!name.empty(), "model config: empty name");
}

nlohmann::json ModelConfig::ToJson() const {
  const SuperPointOptions& k = keypoints;
  return {{"name", name},
          {"semantic", semantic},
          {"keypoints",
           {{"ses", k.ses},
            {"nms_radius", k.nms_radius},
            {"alpha", k.alpha},
            {"r_min", k.r_min},
            {"r_max", k.r_max},
            {"detection_threshold", k.detection_threshold},
            {"remove_borders", k.remove_borders}}},
          {"matcher", matcher.ToJson()}};
}

ModelConfig ModelConfig::FromJson(const nlohmann::json& j) {
  ModelConfig c;
  for (const auto& [key, value] : j.items()) {
    if (key == "name") {
      value.get_to(c.name);
    } else if (key == "semantic") {
      value.get_to(c.semantic);
    } else if (key == "matcher") {
      c.matcher = MatcherConfig::FromJson(value);
    } else if (key == "keypoints") {
      SuperPointOptions& k = c.keypoints;
      for (const auto& [field, v] : value.items()) {
        if (field == "ses") v.get_to(k.ses);
        else if (field == "nms_radius") v.get_to(k.nms_radius);
        else if (field == "alpha") v.get_to(k.alpha);
        else if (field == "r_min") v.get_to(k.r_min);
        else if (field == "r_max") v.get_to(k.r_max);
        else if (field == "detection_threshold") v.get_to(k.detection_threshold);
        else if (field == "remove_borders") v.get_to(k.remove_borders);
        else Fail("model config: unknown keypoints key '", field, "'");
      }
    } else {
      Fail("model config: unknown key '", key, "'");
    }
  }
  c.Check();
  return c;
}

std::vector<std::string> ModelConfig::Names() {
  return {"fastmapglue", "mapglue", "fastmapglue-superpoint", "mapglue-superpoint", "mapglue-nograph",
          "mapglue-nograph-superpoint"};
}

ModelConfig ModelConfig::Named(const std::string& name) {
  ModelConfig c;
  c.name = name;
  const bool known = [&] {
    for (const auto& n : Names())
      if (n == name) return true;
    return false;
  }();
  if (!known) {
    std::string list;
    for (const auto& n : Names()) list += (list.empty() ? "" : ", ") + n;
    Fail("unknown model '", name, "' (known: ", list, ")");
  }
  c.semantic = name.rfind("mapglue", 0) == 0;
  c.keypoints.ses = name.find("superpoint") == std::string::npos;
  const bool graphs = name.find("nograph") == std::string::npos;
  c.matcher.intra_graph = graphs;
  c.matcher.semantic_graph = graphs && c.semantic;
  c.matcher.semantic_dim = c.semantic ? 256 : 0;
  return c;
}

ModelConfig ReadModelConfig(const SafeTensors& file) {
  const auto it = file.metadata.find("mapglue_config");
  Require(it != file.metadata.end(), file.source, ": not a mapglue model (no 'mapglue_config' metadata)");
  try {
    return ModelConfig::FromJson(nlohmann::json::parse(it->second));
  } catch (const nlohmann::json::exception& e) {
    Fail(file.source, ": bad mapglue_config: ", e.what());
  } catch (const Error& e) {
    Fail(file.source, ": ", e.what());
  }
}

std::string SuperPointPrefix(const SafeTensors& file) {
  return file.metadata.count("mapglue_config") ? "superpoint." : "";
}

std::string DefaultModelPath(const std::string& name) {
  std::vector<fs::path> dirs;
  if (const char* env = std::getenv("MAPGLUE_WEIGHTS")) dirs.emplace_back(env);
  std::error_code ec;
  for (const auto& d : ModelSearchDirs()) dirs.emplace_back(d);
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    dirs.push_back(exe.parent_path() / "weights"), dirs.push_back(exe.parent_path().parent_path() / "weights");
    dirs.push_back(exe.parent_path().parent_path() / MAPGLUE_WEIGHTS_SUBDIR);  // an installed CLI: PREFIX/bin
  }
  dirs.emplace_back(MAPGLUE_INSTALL_WEIGHTS_DIR);
  dirs.emplace_back(fs::path(MAPGLUE_SOURCE_DIR) / "weights");
  for (const auto& d : dirs) {
    const fs::path p = d / (name + ".safetensors");
    if (fs::exists(p, ec)) return p.string();
  }
  return "";
}

void WriteInitialModel(const std::string& path, const ModelConfig& config, uint64_t seed) {
  config.Check();
  torch::manual_seed(seed);
  SuperPointNet superpoint;
  MapGlueNet matcher(config.matcher);
  SafeTensors file;
  SaveStateDict(*superpoint, &file, "superpoint.");
  SaveStateDict(*matcher, &file, "matcher.");
  file.metadata["mapglue_config"] = config.ToJson().dump();
  file.metadata["note"] = "initial weights (seed " + std::to_string(seed) + "), not trained";
  WriteSafetensors(path, file);
}

std::unique_ptr<Method> MakeLearnedMethod(const std::string& name, const MethodOptions& options) {
  options.Check();
  const std::string path = options.weights.empty() ? DefaultModelPath(name) : options.weights;
  Require(!path.empty(), "no trained weights for '", name, "' are installed (no ", name, ".safetensors in $MAPGLUE_WEIGHTS, ",
          "share/mapglue/weights of the installation or weights/ of the source tree); give a model file ",
          "(the weights option), or choose a classical method: sift, orb, akaze");
  const SafeTensors file = ReadSafetensors(path);
  ModelConfig config = ReadModelConfig(file);
  config.keypoints.max_keypoints = options.max_keypoints;
  config.keypoints.device = options.device;
  config.keypoints.prefix = "superpoint.";
  std::unique_ptr<Extractor> extractor = std::make_unique<SuperPointExtractor>(config.keypoints, file);
  if (config.semantic) {
    Require(!options.semantic_weights.empty(), "model '", config.name, "' (", path, ") needs MobileSAM's image ",
            "encoder for its semantic descriptors: give its file (the semantic_weights option; see the README, "
            "'Semantic descriptors (MobileSAM)'); mapglue does not run it on random weights");
    SemanticOptions semantic;
    semantic.weights = options.semantic_weights;
    semantic.device = options.device;
    extractor = std::make_unique<SemanticExtractor>(std::move(extractor), semantic);
  }
  auto matcher = MakeLearnedMatcher(config.matcher, file, "matcher.", options.device, options.precision);
  return std::make_unique<Method>(config.name, std::move(extractor), std::move(matcher));
}

}  // namespace mapglue
