// The synthetic scene generator: one layout, rendered as a map and as an aerial image (the parts
// are in synthetic_layout.h).
#include "mapglue/data/synthetic.h"

#include <filesystem>

#include "mapglue/core/error.h"
#include "mapglue/data/synthetic_layout.h"
#include "mapglue/io/image.h"

namespace mapglue {

void SceneOptions::Check() const {
  Require(size.width >= 64 && size.height >= 64 && size.width <= 8192 && size.height <= 8192,
          "scene size must be 64..8192 px per side, got ", size.width, "x", size.height);
}

SyntheticScene GenerateScene(const SceneOptions& options) {
  options.Check();
  const synthetic::Layout layout = synthetic::MakeLayout(options.size, options.seed);
  return {synthetic::RenderMap(layout, options.size), synthetic::RenderAerial(layout, options.size)};
}

std::string WriteSceneSet(const std::string& dir, int count, uint64_t first_seed, const cv::Size& size) {
  Require(count >= 1, "scene set: count must be >= 1, got ", count);
  SceneOptions{size, first_seed}.Check();  // before any folder is made
  const std::filesystem::path root(dir);
  std::filesystem::create_directories(root / "map");
  std::filesystem::create_directories(root / "aerial");
  for (int i = 0; i < count; ++i) {
    const SceneOptions options{size, first_seed + static_cast<uint64_t>(i)};
    const SyntheticScene s = GenerateScene(options);
    const std::string name = "s" + std::to_string(options.seed) + ".png";
    SaveImage((root / "map" / name).string(), s.map);
    SaveImage((root / "aerial" / name).string(), s.aerial);
  }
  return "aligned:" + (root / "map").string() + "," + (root / "aerial").string();
}

}  // namespace mapglue
