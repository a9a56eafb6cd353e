// A seeded synthetic scene: one vector layout of roads, building blocks, water and vegetation,
// rendered twice and aligned: as a flat-coloured electronic map and as a textured aerial image.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>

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

// Writes `count` scenes of `size`, seeds first_seed, first_seed + 1, ..., as pixel-aligned pairs
// DIR/map/sSEED.png and DIR/aerial/sSEED.png (folders created as needed), and returns the
// dataset spec that reads them, "aligned:DIR/map,DIR/aerial".
std::string WriteSceneSet(const std::string& dir, int count, uint64_t first_seed, const cv::Size& size);

}  // namespace mapglue
