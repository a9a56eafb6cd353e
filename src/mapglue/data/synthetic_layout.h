// The parts of the synthetic scene generator (synthetic.h), shared by its three files: the vector
// layout (synthetic_layout.cc), its rendering as a map (synthetic_map.cc) and as an aerial image
// (synthetic_aerial.cc). Internal to data/.
#pragma once

#include <array>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

namespace mapglue::synthetic {

constexpr double kPi = 3.14159265358979323846;
constexpr int kShift = 3;  // sub-pixel bits for OpenCV drawing
using Polyline = std::vector<cv::Point2f>;

inline float F(double v) { return static_cast<float>(v); }

// ---- the layout: what the two renderings show ----------------------------------------------------

struct Road {
  Polyline points;
  float width = 8;
  bool major = false;
};

enum class Cover { kPark, kField, kForest };

struct Patch {
  Polyline outline;
  Cover cover = Cover::kPark;
  float stripe_angle = 0;  // fields only
  int tone = 0;            // index into the aerial palette of its cover
};

struct Building {
  std::array<cv::Point2f, 4> corners;
  int roof = 0;
  bool gable = false;
  float height = 3;  // shadow length in px
};

struct Layout {
  std::vector<Road> roads, rivers;
  std::vector<Polyline> lakes;
  std::vector<Patch> patches;
  std::vector<Building> buildings;
  uint64_t texture_seed = 0;
};

using Quad = std::array<cv::Point2f, 4>;  // p00, p10, p11, p01

inline cv::Point2f Bilinear(const Quad& q, double u, double v) {
  return F((1 - u) * (1 - v)) * q[0] + F(u * (1 - v)) * q[1] + F(u * v) * q[2] + F((1 - u) * v) * q[3];
}

// The seeded layout of a scene of `size`.
Layout MakeLayout(cv::Size size, uint64_t seed);

// ---- drawing, anti-aliased with kShift sub-pixel bits -------------------------------------------

// Polyline points in OpenCV's fixed-point drawing coordinates.
std::vector<cv::Point> Fixed(const Polyline& line);
void Stroke(cv::Mat& img, const Polyline& line, const cv::Scalar& color, float width);
void Fill(cv::Mat& img, const Polyline& outline, const cv::Scalar& color);

// ---- the renderings (CV_8UC3 RGB) ---------------------------------------------------------------

// Flat colours, navigation-map style.
cv::Mat RenderMap(const Layout& layout, cv::Size size);
// Textured, aerial-photo style, pixel-aligned with the map.
cv::Mat RenderAerial(const Layout& layout, cv::Size size);

}  // namespace mapglue::synthetic
