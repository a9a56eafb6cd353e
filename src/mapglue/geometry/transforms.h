// Random transforms: the benchmark's Easy/Normal/Hard (paper section V.A) and training augmentation.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <random>
#include <string>

#include "mapglue/geometry/homography.h"

namespace mapglue {

enum class Difficulty { kEasy, kNormal, kHard };

const char* DifficultyName(Difficulty d);  // "easy", "normal", "hard"
// Parses "easy" / "normal" / "hard" (case-insensitive); throws Error otherwise.
Difficulty ParseDifficulty(const std::string& name);

// Parameter ranges of a similarity-type random transform: rotation about the image centre by
// U(-max_rotation_deg, max_rotation_deg), isotropic scale U(min_scale, max_scale) about the centre,
// then a translation of U(-max_translation, max_translation) times the width / height.
struct TransformRanges {
  double max_rotation_deg = 36;
  double min_scale = 0.9, max_scale = 1.1;
  double max_translation = 0.10;
  void Check() const;
};

// The paper's levels: Easy (36 deg, 0.9-1.1, 10 %), Normal (72, 0.8-1.2, 20 %), Hard (180, 0.7-1.3, 30 %).
TransformRanges RangesFor(Difficulty difficulty);

// One drawn transform, with the parameters it was built from.
struct SampledTransform {
  Homography H;  // maps pixels of the original image to pixels of the transformed one
  double rotation_deg = 0, scale = 1, tx = 0, ty = 0;  // tx, ty in pixels
};

// Draws a transform for an image of `size` (the output canvas has the same size).
SampledTransform SampleTransform(const TransformRanges& ranges, const cv::Size& size, std::mt19937_64& rng);

// The transform with given parameters (rotation about the centre, then scale, then translation).
Homography SimilarityAboutCentre(const cv::Size& size, double rotation_deg, double scale, double tx, double ty);
// The perspective terms (p20, p21) of a homography's last row, about the centre of an image of
// `size` (the centre is kept): a mild oblique view, composed with SimilarityAboutCentre.
Homography PerspectiveAboutCentre(const cv::Size& size, double p20, double p21);

// A seed for one (base seed, pair, difficulty, repeat) cell, independent of which pairs are run.
uint64_t CellSeed(uint64_t base_seed, const std::string& pair_name, Difficulty difficulty, int repeat);

}  // namespace mapglue
