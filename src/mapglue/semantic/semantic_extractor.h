// An Extractor with MapGlue's semantic descriptors: keypoints and structural descriptors from
// another extractor, d_sem from MobileSAM's encoder (semantic.h) sampled at the same keypoints.
// Torch-free header.
#pragma once

#include <memory>
#include <string>

#include "mapglue/features/features.h"
#include "mapglue/semantic/semantic.h"

namespace mapglue {

class SemanticExtractor : public Extractor {
 public:
  // Loads the encoder (options.weights; throws Error naming a missing or bad file).
  SemanticExtractor(std::unique_ptr<Extractor> keypoints, const SemanticOptions& options);
  std::string Name() const override;  // the keypoint extractor's name + "+mobilesam"
  // The keypoint extractor's features with Features::semantic filled.
  Features Extract(const Image& image) override;

 private:
  std::unique_ptr<Extractor> keypoints_;
  SemanticEncoder encoder_;
};

}  // namespace mapglue
