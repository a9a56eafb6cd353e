// The synthetic scene generator: one layout, rendered as a map and as an aerial image (the parts
// are in synthetic_layout.h).
#include "mapglue/data/synthetic.h"

#include "mapglue/core/error.h"
#include "mapglue/data/synthetic_layout.h"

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

}  // namespace mapglue
