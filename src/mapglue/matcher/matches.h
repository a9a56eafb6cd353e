// Correspondences between two feature sets, and the matcher interface.
#pragma once

#include <string>
#include <vector>

#include "mapglue/features/features.h"

namespace mapglue {

struct Matches {
  std::vector<int> indices0;   // [M] into features0
  std::vector<int> indices1;   // [M] into features1
  std::vector<float> scores;   // [M] confidence, higher is better
  size_t size() const { return indices0.size(); }
};

class Matcher {
 public:
  virtual ~Matcher() = default;
  virtual std::string Name() const = 0;
  virtual Matches Match(const Features& features0, const Features& features1) = 0;
};

}  // namespace mapglue
