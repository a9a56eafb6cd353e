#include <torch/torch.h>

#include "mapglue/pipeline/model.h"

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/search_dirs.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/features/superpoint.h"
#include "mapglue/features/superpoint_extractor.h"
#include "mapglue/matcher/learned_matcher.h"
#include "mapglue/matcher/mapglue_net.h"
#include "mapglue/matcher/nearest_neighbour.h"
#include "mapglue/semantic/semantic_extractor.h"
#include "mapglue_build_info.h"

namespace fs = std::filesystem;

namespace mapglue {

std::string DefaultModelPath(const std::string& name) {
  std::vector<fs::path> dirs;
  if (const char* env = std::getenv("MAPGLUE_WEIGHTS")) dirs.emplace_back(env);
  std::error_code ec;
  for (const auto& d : ModelSearchDirs()) dirs.emplace_back(d);
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    dirs.push_back(exe.parent_path() / "weights"), dirs.push_back(exe.parent_path().parent_path() / "weights");
    dirs.push_back(exe.parent_path().parent_path() / MAPGLUE_WEIGHTS_SUBDIR);  // an installed CLI: PREFIX/bin
    // A program one folder down the build tree (build/tests, build/bench): its checkout's, as the
    // CLI in build/ finds them, ahead of an installed copy.
    dirs.push_back(exe.parent_path().parent_path().parent_path() / "weights");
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
  const ModelConfig config = AblationOf(ReadModelConfig(file), name, path);
  SuperPointOptions superpoint;
  superpoint.keypoints = config.keypoints;
  superpoint.prefix = "superpoint.";
  if (options.fine_matching && file.contains_prefix("fine.")) superpoint.fine_prefix = "fine.";
  superpoint.fine_centred = config.fine_centred;
  superpoint.fine_temperature = config.fine_temperature;
  superpoint.max_keypoints = options.max_keypoints;
  superpoint.device = options.device;
  superpoint.precision = options.precision;
  std::unique_ptr<Extractor> extractor = std::make_unique<SuperPointExtractor>(superpoint, file);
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
  return std::make_unique<Method>(name, std::move(extractor), std::move(matcher), path);
}

}  // namespace mapglue
