// `mapglue train`: trains a learned model (paper sections IV.E, V.A) into a run folder.
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/train/trainer.h"

namespace mapglue::cli {
namespace {

// The CLI's default data: the layout beside the project (../shared/data, relative to where it runs).
const char* const kDataRoot = "../shared/data/";

// The library's defaults with the CLI's training mix and validation set in kDataRoot.
TrainConfig DefaultConfig() {
  const std::string d = kDataRoot;
  TrainConfig c;
  c.data.sources = {{"srif:" + d + "srif/Optical-Map", 4, ""},
                    {"srif:" + d + "srif/Optical-Optical", 1, ""},
                    {"srif:" + d + "srif/Optical-Infrared", 1, ""},
                    {"srif:" + d + "srif/Optical-Depth", 1, ""},
                    {"srif:" + d + "srif/Nighttime", 1, ""},
                    {"nirvis:" + d + "nir-vis-rs", 1, ""},
                    {"suffix:" + d + "3mos,_optical,_sar", 1, ""},
                    {"aligned:" + d + "roadscene/visible," + d + "roadscene/infrared", 0.5, ""}};
  c.validation.dataset = "srif:" + d + "srif/Optical-Map";
  return c;
}

class TrainCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override {
    CLI::App* sub = app.add_subcommand("train", "Train a learned model (FastMapGlue) into a run folder");
    sub->add_option("--config", config_, "JSON training configuration (see --print-config for every key)");
    sub->add_option("--out", out_, "Run folder: config.json, log.csv, val.csv, checkpoint.pt, model.safetensors");
    sub->add_flag("--resume", resume_, "Continue the run in --out from its checkpoint (uses its config.json)");
    sub->add_option("--device", device_, "cpu or cuda")->capture_default_str();
    sub->add_flag("--print-config", print_config_, "Write the default configuration to stdout and exit");
    sub->add_option("--export", export_, "Export the checkpoint of --out as a model file and exit");
    sub->add_flag("--export-f32", export_f32_, "With --export: store F32 instead of F16");
    return sub;
  }

  int Run() override {
    if (print_config_) {
      std::cout << DefaultConfig().ToJson().dump(2) << "\n";
      return 0;
    }
    Require(!out_.empty(), "train: --out DIR is required");
    if (!export_.empty()) {
      ExportCheckpoint(out_, export_, !export_f32_);
      std::cerr << "wrote " << export_ << "\n";
      return 0;
    }
    TrainConfig config = DefaultConfig();
    if (!config_.empty() && !resume_) {
      const std::vector<char> bytes = ReadFileBytes(config_);
      try {
        config = TrainConfig::FromJson(nlohmann::json::parse(bytes.begin(), bytes.end()), config);
      } catch (const nlohmann::json::exception& e) {
        Fail(config_, ": ", e.what());
      } catch (const Error& e) {
        Fail(config_, ": ", e.what());
      }
    } else if (!config_.empty()) {
      std::cerr << "train: --resume uses " << out_ << "/config.json; --config is ignored\n";
    }
    Trainer trainer(config, out_, resume_, device_);
    std::cerr << "train: " << out_ << (resume_ ? " resumed at step " : " from step ") << trainer.step() << " of "
              << trainer.config().optimizer.steps << "\n";
    trainer.Run();
    return 0;
  }

 private:
  std::string config_, out_, device_ = "cpu", export_;
  bool resume_ = false, print_config_ = false, export_f32_ = false;
};

}  // namespace

std::unique_ptr<Command> MakeTrainCommand() {
  return std::make_unique<TrainCommand>();
}

}  // namespace mapglue::cli
