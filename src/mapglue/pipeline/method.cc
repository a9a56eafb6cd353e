#include "mapglue/pipeline/method.h"

#include <filesystem>
#include <functional>
#include <utility>

#include "mapglue/core/error.h"
#include "mapglue/core/text.h"
#include "mapglue/core/names.h"
#include "mapglue/core/safetensors.h"
#include "mapglue/features/classical.h"
#include "mapglue/features/superpoint_extractor.h"
#include "mapglue/matcher/nearest_neighbour.h"
#include "mapglue/pipeline/model.h"

namespace mapglue {

void MethodOptions::Check() const {
  Require(max_keypoints > 0, "max keypoints must be > 0, got ", max_keypoints);
  Require(device == "cpu" || device == "cuda", "device must be cpu or cuda, got '", device, "'");
  Require(precision == "auto" || precision == "fp32" || precision == "bf16",
          "precision must be auto, fp32 or bf16, got '", precision, "'");
  Require(weights.empty() || std::filesystem::is_regular_file(weights), weights, ": no such model file");
  Require(semantic_weights.empty() || std::filesystem::is_regular_file(semantic_weights), semantic_weights,
          ": no such file (the semantic descriptors' MobileSAM image encoder)");
}

Method::Method(std::string name, std::unique_ptr<Extractor> extractor, std::unique_ptr<Matcher> matcher,
               std::string model_file)
    : name_(std::move(name)),
      model_file_(std::move(model_file)),
      extractor_(std::move(extractor)),
      matcher_(std::move(matcher)) {}

namespace {

using Factory = std::function<std::unique_ptr<Method>(const MethodOptions&)>;

std::unique_ptr<Method> Classical(const std::string& name, ClassicalKind kind, NearestNeighbourOptions nn,
                                  const MethodOptions& options) {
  ClassicalOptions extractor;
  extractor.kind = kind;
  extractor.max_keypoints = options.max_keypoints;
  return std::make_unique<Method>(name, MakeClassicalExtractor(extractor), MakeNearestNeighbourMatcher(nn));
}

// SuperPoint or SES keypoints and descriptors, matched by mutual nearest neighbours. The weights are
// a SuperPoint file, or a mapglue model file, whose SuperPoint (superpoint.*) is then used alone.
std::unique_ptr<Method> SuperPointMnn(const std::string& name, bool ses, const MethodOptions& options) {
  Require(!options.weights.empty(), "method ", name, " needs a weights file (the weights option): SuperPoint's (see the README on ",
          "converting an official checkpoint), or a mapglue model file such as the shipped fastmapglue.safetensors");
  const SafeTensors file = ReadSafetensors(options.weights);
  SuperPointOptions sp;
  sp.weights = options.weights;
  sp.prefix = SuperPointPrefix(file);
  sp.keypoints.ses = ses;
  sp.max_keypoints = options.max_keypoints;
  sp.device = options.device;
  return std::make_unique<Method>(name, std::make_unique<SuperPointExtractor>(sp, file),
                                  MakeNearestNeighbourMatcher({0.0, true}), options.weights);
}

const std::vector<std::pair<std::string, Factory>>& Registry() {
  static const std::vector<std::pair<std::string, Factory>> registry = {
      {"sift", [](const MethodOptions& o) { return Classical("sift", ClassicalKind::kSift, {0.8, false}, o); }},
      {"orb", [](const MethodOptions& o) { return Classical("orb", ClassicalKind::kOrb, {0.8, true}, o); }},
      {"akaze", [](const MethodOptions& o) { return Classical("akaze", ClassicalKind::kAkaze, {0.8, true}, o); }},
      {"superpoint-mnn", [](const MethodOptions& o) { return SuperPointMnn("superpoint-mnn", false, o); }},
      {"ses-mnn", [](const MethodOptions& o) { return SuperPointMnn("ses-mnn", true, o); }},
  };
  return registry;
}

}  // namespace

std::vector<std::string> MethodNames() {
  std::vector<std::string> names = ModelConfig::Names();
  for (const auto& entry : Registry()) names.push_back(entry.first);
  return names;
}

bool IsLearnedMethod(const std::string& name) {
  return IsOneOf(name, ModelConfig::Names());
}

std::unique_ptr<Method> MakeMethod(const std::string& name, const MethodOptions& options) {
  options.Check();
  for (const auto& [known, factory] : Registry())
    if (known == name) return factory(options);
  RequireOneOf(name, MethodNames(), "method");
  return MakeLearnedMethod(name, options);
}

std::vector<std::unique_ptr<Method>> MakeMethods(const std::string& names, const MethodOptions& options) {
  std::vector<std::unique_ptr<Method>> methods;
  for (const std::string& name : Split(names, '+')) {
    Require(!name.empty(), "method '", names, "': an empty name in the '+' list");
    methods.push_back(MakeMethod(name, options));  // the classical methods ignore the weight files
  }
  return methods;
}

}  // namespace mapglue
