// `mapglue model FILE [--set KEY=VALUE ...] [--average OTHER ...] [--out OUT]`: prints a model
// file's configuration (its `mapglue_config` metadata over ModelConfig's defaults), or changes keys
// of it and writes the file again with the same tensors: settings chosen after training, such as
// the fine head's temperature, without retraining. `--average` writes the mean of FILE's weights
// and the OTHERs' (checkpoints of one run: stochastic weight averaging), with FILE's configuration.
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "mapglue/core/error.h"
#include "mapglue/core/safetensors.h"
#include "mapglue/pipeline/model.h"

namespace mapglue::cli {
namespace {

// Sets `key` (dots for nested objects, e.g. "matcher.filter_threshold") in `config` to the JSON
// `value`; the key must be one the configuration has.
void SetKey(nlohmann::json* config, const std::string& assignment) {
  const size_t eq = assignment.find('=');
  Require(eq != std::string::npos && eq > 0, "--set: expected KEY=VALUE, got '", assignment, "'");
  const std::string key = assignment.substr(0, eq), text = assignment.substr(eq + 1);
  nlohmann::json value;
  try {
    value = nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception&) {
    Fail("--set ", key, ": the value '", text, "' is not JSON (strings need quotes)");
  }
  nlohmann::json* at = config;
  size_t begin = 0;
  while (true) {
    const size_t dot = key.find('.', begin);
    const std::string part = key.substr(begin, dot == std::string::npos ? std::string::npos : dot - begin);
    Require(at->is_object() && at->contains(part), "--set: the model configuration has no key '", key, "'");
    at = &(*at)[part];
    if (dot == std::string::npos) break;
    begin = dot + 1;
  }
  *at = value;
}

class ModelCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override {
    CLI::App* sub = app.add_subcommand("model", "Print a model file's configuration, or set keys of it");
    sub->add_option("file", path_, "Model file (.safetensors with mapglue_config metadata)")->required();
    sub->add_option("--set", sets_,
                    "KEY=VALUE (VALUE in JSON; dots for nested keys, e.g. fine_temperature=0.03); repeatable");
    sub->add_option("--average", averaged_,
                    "Average FILE's weights with these model files' (same architecture); needs --out");
    sub->add_option("--out", out_, "Write the changed file here (default: replace FILE, atomically)");
    return sub;
  }
  int Run() override {
    SafeTensors file = ReadSafetensors(path_);
    if (!averaged_.empty()) {
      Require(!out_.empty(), "model --average: give --out (FILE is not replaced by an average)");
      std::vector<SafeTensors> files{file};
      std::string note = "average of " + std::to_string(averaged_.size() + 1) + " model files: " + path_;
      for (const std::string& other : averaged_) {
        files.push_back(ReadSafetensors(other));
        note += ", " + other;
      }
      file = AverageSafetensors(files);
      file.metadata["note"] = note;
    }
    nlohmann::json config = ReadModelConfig(file).ToJson();
    for (const std::string& s : sets_) SetKey(&config, s);
    ModelConfig checked;
    try {
      checked = ModelConfig::FromJson(config);
      checked.Check();
    } catch (const Error& e) {
      Fail(path_, ": ", e.what());
    }
    if (!sets_.empty() || !averaged_.empty() || !out_.empty()) {
      file.metadata["mapglue_config"] = checked.ToJson().dump();
      const std::string out = out_.empty() ? path_ : out_;
      // Written beside OUT and loaded before it replaces OUT: a key that changes the architecture
      // (matcher.n_layers, say) no longer fits the tensors and is refused.
      const std::string staged = out + ".staged";
      WriteSafetensors(staged, file);
      try {
        if (!checked.semantic) {
          MethodOptions load;
          load.weights = staged;
          MakeLearnedMethod(checked.name, load);
        }
      } catch (const Error& e) {
        std::filesystem::remove(staged);
        Fail(path_, ": the changed configuration does not fit the file's tensors: ", e.what());
      }
      std::filesystem::rename(staged, out);
      std::cerr << "model: wrote " << out << "\n";
    }
    std::cout << checked.ToJson().dump(2) << "\n";
    return 0;
  }

 private:
  std::string path_, out_;
  std::vector<std::string> sets_, averaged_;
};

}  // namespace

std::unique_ptr<Command> MakeModelCommand() { return std::make_unique<ModelCommand>(); }

}  // namespace mapglue::cli
