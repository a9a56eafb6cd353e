// A seeded synthetic scene: one vector layout of roads, building blocks, water and vegetation,
// rendered twice and aligned: as a flat-coloured electronic map and as a textured aerial image.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>

namespace mapglue {

struct SceneOptions {
  cv::Size size{640, 480};
  uint64_t seed = 1;
  void Check() const;
};

struct SyntheticScene {
  cv::Mat map;     // CV_8UC3 RGB, flat colours (navigation-map style)
  cv::Mat aerial;  // CV_8UC3 RGB, textured (aerial-photo style), pixel-aligned with `map`
};

// Same options, same pixels.
SyntheticScene GenerateScene(const SceneOptions& options);

}  // namespace mapglue
