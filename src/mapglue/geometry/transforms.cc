#include "mapglue/geometry/transforms.h"

#include <algorithm>
#include <cctype>
#include <cmath>

#include "mapglue/core/error.h"
#include "mapglue/core/text.h"

namespace mapglue {

const char* DifficultyName(Difficulty d) {
  switch (d) {
    case Difficulty::kEasy: return "easy";
    case Difficulty::kNormal: return "normal";
    case Difficulty::kHard: return "hard";
  }
  return "?";
}

Difficulty ParseDifficulty(const std::string& name) {
  const std::string lower = ToLower(name);
  if (lower == "easy") return Difficulty::kEasy;
  if (lower == "normal") return Difficulty::kNormal;
  if (lower == "hard") return Difficulty::kHard;
  Fail("unknown difficulty '", name, "' (expected easy, normal or hard)");
}

void TransformRanges::Check() const {
  Require(max_rotation_deg >= 0 && max_rotation_deg <= 180, "max rotation must be in [0, 180] degrees, got ",
          max_rotation_deg);
  Require(min_scale > 0 && min_scale <= max_scale, "scale range must satisfy 0 < min <= max, got [", min_scale,
          ", ", max_scale, "]");
  Require(max_translation >= 0 && max_translation < 1, "max translation must be in [0, 1), got ", max_translation);
}

TransformRanges RangesFor(Difficulty difficulty) {
  switch (difficulty) {
    case Difficulty::kEasy: return {36, 0.9, 1.1, 0.10};
    case Difficulty::kNormal: return {72, 0.8, 1.2, 0.20};
    case Difficulty::kHard: return {180, 0.7, 1.3, 0.30};
  }
  Fail("invalid difficulty");
}

Homography SimilarityAboutCentre(const cv::Size& size, double rotation_deg, double scale, double tx, double ty) {
  const double cx = 0.5 * (size.width - 1), cy = 0.5 * (size.height - 1);
  const double a = rotation_deg * CV_PI / 180.0;
  const double c = scale * std::cos(a), s = scale * std::sin(a);
  const Homography about_centre{c, -s, 0, s, c, 0, 0, 0, 1};
  return Translation(cx + tx, cy + ty) * about_centre * Translation(-cx, -cy);
}

Homography PerspectiveAboutCentre(const cv::Size& size, double p20, double p21) {
  const double cx = 0.5 * (size.width - 1), cy = 0.5 * (size.height - 1);
  const Homography p{1, 0, 0, 0, 1, 0, p20, p21, 1};
  return Translation(cx, cy) * p * Translation(-cx, -cy);
}

SampledTransform SampleTransform(const TransformRanges& ranges, const cv::Size& size, std::mt19937_64& rng) {
  ranges.Check();
  // Explicit formulas rather than std::uniform_real_distribution, whose output is not specified
  // identically across standard libraries: the same seed must give the same numbers everywhere.
  auto uniform = [&rng](double lo, double hi) {
    const double u = static_cast<double>(rng() >> 11) * (1.0 / 9007199254740992.0);  // [0, 1)
    return lo + (hi - lo) * u;
  };
  SampledTransform t;
  t.rotation_deg = uniform(-ranges.max_rotation_deg, ranges.max_rotation_deg);
  t.scale = uniform(ranges.min_scale, ranges.max_scale);
  t.tx = uniform(-ranges.max_translation, ranges.max_translation) * size.width;
  t.ty = uniform(-ranges.max_translation, ranges.max_translation) * size.height;
  t.H = SimilarityAboutCentre(size, t.rotation_deg, t.scale, t.tx, t.ty);
  return t;
}

uint64_t CellSeed(uint64_t base_seed, const std::string& pair_name, Difficulty difficulty, int repeat) {
  // FNV-1a over the name, mixed with the other fields by splitmix64.
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : pair_name) h = (h ^ c) * 1099511628211ull;
  auto mix = [](uint64_t z) {
    z += 0x9e3779b97f4a7c15ull;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  };
  return mix(mix(mix(base_seed) ^ h) ^ (static_cast<uint64_t>(difficulty) << 32 | static_cast<uint32_t>(repeat)));
}

}  // namespace mapglue
