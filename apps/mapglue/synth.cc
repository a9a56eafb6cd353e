// `mapglue synth`: write generated map/aerial scenes as pixel-aligned pairs, DIR/map/sSEED.png and
// DIR/aerial/sSEED.png, readable as the dataset "aligned:DIR/map,DIR/aerial" (training data for
// the demo's kind of scene, or test pairs).
#include <filesystem>
#include <iostream>

#include "commands.h"
#include "mapglue/core/error.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/io/image.h"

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
    sub->add_option("--width", scene_.size.width, "Scene width")->capture_default_str();
    sub->add_option("--height", scene_.size.height, "Scene height")->capture_default_str();
    return sub;
  }

  int Run() override {
    Require(count_ >= 1, "synth: --count must be >= 1, got ", count_);
    scene_.Check();
    const std::filesystem::path dir(out_);
    std::filesystem::create_directories(dir / "map");
    std::filesystem::create_directories(dir / "aerial");
    for (int i = 0; i < count_; ++i) {
      scene_.seed = first_seed_ + static_cast<uint64_t>(i);
      const SyntheticScene s = GenerateScene(scene_);
      const std::string name = "s" + std::to_string(scene_.seed) + ".png";
      SaveImage((dir / "map" / name).string(), s.map);
      SaveImage((dir / "aerial" / name).string(), s.aerial);
    }
    std::cout << "synth: wrote " << count_ << " pairs to " << (dir / "map").string() << " and "
              << (dir / "aerial").string() << "\n";
    return 0;
  }

 private:
  std::string out_;
  int count_ = 100;
  uint64_t first_seed_ = 1000;
  SceneOptions scene_;
};

}  // namespace

std::unique_ptr<Command> MakeSynthCommand() { return std::make_unique<SynthCommand>(); }

}  // namespace mapglue::cli
