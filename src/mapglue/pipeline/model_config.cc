// ModelConfig: the named models and ablations, their JSON, and a model file's configuration.
// Torch-free (the fuzz target of the configuration readers builds it alone).
#include <nlohmann/json.hpp>

#include "mapglue/core/config_json.h"
#include "mapglue/core/error.h"
#include "mapglue/core/names.h"
#include "mapglue/pipeline/model.h"

namespace mapglue {

void ModelConfig::Check() const {
  keypoints.Check();
  matcher.Check();
  RequireOneOf(name, Names(), "model.name");
  Require(fine_temperature > 0 && std::isfinite(fine_temperature), "model.fine_temperature must be > 0, got ",
          fine_temperature);
}

nlohmann::json ModelConfig::ToJson() const {
  return ConfigToJson(*this);
}

ModelConfig ModelConfig::FromJson(const nlohmann::json& j) {
  return CheckedConfigFromJson<ModelConfig>(j, "model config");
}

std::vector<std::string> ModelConfig::Names() {
  return {"fastmapglue", "mapglue", "fastmapglue-superpoint", "mapglue-superpoint", "mapglue-nograph",
          "mapglue-nograph-superpoint"};
}

ModelConfig ModelConfig::Named(const std::string& name) {
  RequireOneOf(name, Names(), "model");
  ModelConfig c;
  c.name = name;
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

ModelConfig AblationOf(const ModelConfig& trained, const std::string& name, const std::string& path) {
  if (name == trained.name) return trained;
  const ModelConfig row = ModelConfig::Named(name);
  Require(row.semantic == trained.semantic, "method '", name, "' ", row.semantic ? "needs" : "has no",
          " semantic descriptors, but ", path, " holds a '", trained.name, "' model trained ",
          trained.semantic ? "with" : "without", " them (its ablations: ",
          trained.semantic ? "mapglue, mapglue-superpoint, mapglue-nograph, mapglue-nograph-superpoint"
                           : "fastmapglue, fastmapglue-superpoint",
          ")");
  ModelConfig c = trained;
  c.name = name;
  c.keypoints.ses = row.keypoints.ses;
  c.matcher.intra_graph = row.matcher.intra_graph;
  c.matcher.semantic_graph = row.matcher.semantic_graph;
  return c;
}

}  // namespace mapglue
