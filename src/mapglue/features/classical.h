// OpenCV's classical detectors/descriptors: the baselines of the benchmark.
#pragma once

#include <memory>
#include <string>

#include "mapglue/features/features.h"

namespace mapglue {

enum class ClassicalKind { kSift, kOrb, kAkaze };

struct ClassicalOptions {
  ClassicalKind kind = ClassicalKind::kSift;
  int max_keypoints = 2048;  // paper: 2048 for every sparse method; strongest responses kept
  void Check() const;
};

// SIFT (float, 128-d), ORB (binary, 256 bits) or AKAZE (binary, 486 bits) on the gray image.
std::unique_ptr<Extractor> MakeClassicalExtractor(const ClassicalOptions& options);

}  // namespace mapglue
