// `mapglue synth`: write generated map/aerial scenes as pixel-aligned pairs, DIR/map/sSEED.png and
// DIR/aerial/sSEED.png, readable as the dataset "aligned:DIR/map,DIR/aerial" (training data for
// the demo's kind of scene, or test pairs).
#include <filesystem>
#include <iostream>

#include "commands.h"
#include "mapglue/core/error.h"
#include "mapglue/data/synthetic.h"

namespace mapglue::cli {
namespace {

class SynthCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override {
    CLI::App* sub = app.add_subcommand("synth", "Write generated map/aerial scenes as aligned pairs (DIR/map, DIR/aerial)");
    sub->add_option("--out", out_, "Output folder")->required();
    sub->add_option("--count", count_, "Number of scenes")->capture_default_str();
    sub->add_option("--first-seed", first_seed_,
                    "Seed of the first scene; the next ones count up (the demo uses seeds 1, 2, ...: start "
                    "elsewhere to keep its scenes out of a training set)")
        ->capture_default_str();
    sub->add_option("--width", size_.width, "Scene width")->capture_default_str();
    sub->add_option("--height", size_.height, "Scene height")->capture_default_str();
    return sub;
  }

  int Run() override {
    Require(count_ >= 1, "synth: --count must be >= 1, got ", count_);
    WriteSceneSet(out_, count_, first_seed_, size_);
    const std::filesystem::path dir(out_);
    std::cout << "synth: wrote " << count_ << " pairs to " << (dir / "map").string() << " and "
              << (dir / "aerial").string() << "\n";
    return 0;
  }

 private:
  std::string out_;
  int count_ = 100;
  uint64_t first_seed_ = 1000;
  cv::Size size_ = SceneOptions().size;
};

}  // namespace

std::unique_ptr<Command> MakeSynthCommand() { return std::make_unique<SynthCommand>(); }

}  // namespace mapglue::cli
