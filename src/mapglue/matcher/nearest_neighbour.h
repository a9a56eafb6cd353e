// Nearest-neighbour descriptor matching (L2 for float descriptors, Hamming for binary ones).
#pragma once

#include <memory>

#include "mapglue/matcher/matches.h"

namespace mapglue {

struct NearestNeighbourOptions {
  // Lowe's ratio test: keep a match when best < ratio * second best distance; 0 disables it.
  double ratio = 0.8;
  // Keep only mutual nearest neighbours.
  bool mutual = false;
  void Check() const;
};

// Match scores are 1 - best / second-best distance (in [0, 1]; 1 when there is no second).
std::unique_ptr<Matcher> MakeNearestNeighbourMatcher(const NearestNeighbourOptions& options);

}  // namespace mapglue
