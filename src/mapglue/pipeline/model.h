// Learned models (FastMapGlue, MapGlue and the ablations of the paper's Table V): their
// configuration, the model file, and the methods built from it.
//
// A model file is one safetensors file: SuperPoint weights under `superpoint.`, the matcher under
// `matcher.`, optionally a fine matching head (FineNet, features/superpoint.h) under
// `fine.`, and the metadata key `mapglue_config` holding ModelConfig as JSON. MobileSAM's image
// encoder is not in it (it is the user's download): semantic models take it from
// MethodOptions::semantic_weights.
#pragma once

#include <cstdint>
#include <memory>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "mapglue/core/safetensors.h"
#include "mapglue/features/keypoint_config.h"
#include "mapglue/matcher/matcher_config.h"
#include "mapglue/pipeline/method.h"

namespace mapglue {

struct ModelConfig {
  std::string name = "fastmapglue";
  KeypointConfig keypoints;  // ses on/off and its parameters (weights come from the model file)
  bool semantic = false;     // MobileSAM descriptors: fusion (Eq. 3) and the semantic graph (Eq. 9)
  MatcherConfig matcher;
  // The fine matching head (when the file has one) centres its features over the image
  // (FineNetImpl::centred); false for heads trained before it existed.
  bool fine_centred = false;
  // Its window softmax's temperature, in matching and in training (FineNetImpl::kTemperature,
  // 0.1, unless a model sets another).
  double fine_temperature = 0.1;
  void Check() const;
  nlohmann::json ToJson() const;
  // Reads the keys present over ModelConfig's defaults; an unknown key is an Error naming it.
  static ModelConfig FromJson(const nlohmann::json& j);
  // The JSON key of every field (core/config_json.h).
  template <class Self, class Visit>
  static void Fields(Self& self, Visit&& visit) {
    visit("name", self.name);
    visit("keypoints", self.keypoints);
    visit("semantic", self.semantic);
    visit("matcher", self.matcher);
    visit("fine_centred", self.fine_centred);
    visit("fine_temperature", self.fine_temperature);
  }
  // fastmapglue, mapglue, and Table V's rows: fastmapglue-superpoint, mapglue-superpoint,
  // mapglue-nograph, mapglue-nograph-superpoint. Throws Error listing them for another name.
  static ModelConfig Named(const std::string& name);
  static std::vector<std::string> Names();
};

// The configuration stored in a model file; Error naming the file when it has none.
ModelConfig ReadModelConfig(const SafeTensors& file);

// The prefix of SuperPoint's tensors in `file`: "superpoint." in a model file, "" in a file of
// SuperPoint weights alone.
std::string SuperPointPrefix(const SafeTensors& file);

// Where the shipped weights of `name` are: $MAPGLUE_WEIGHTS/<name>.safetensors, then weights/ beside
// the program or in the source tree. "" when there are none.
std::string DefaultModelPath(const std::string& name);

// The configuration that runs `trained` (a model file's, `path`) as method `name`: the same when
// `name` is its own; a row of Table V of it otherwise (SES or SuperPoint NMS, graphs on or off, on
// the same weights). Error when the row needs semantic descriptors the model was not trained with,
// or the model has them and the row not (the weights of its fusion would go unused).
ModelConfig AblationOf(const ModelConfig& trained, const std::string& name, const std::string& path);

// A model file with freshly initialised weights (seeded): the start of training, and tests.
void WriteInitialModel(const std::string& path, const ModelConfig& config, uint64_t seed);

// The method of a model: options.weights is the model file ("" = DefaultModelPath(name)).
std::unique_ptr<Method> MakeLearnedMethod(const std::string& name, const MethodOptions& options);

}  // namespace mapglue
