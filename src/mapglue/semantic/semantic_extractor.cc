#include "mapglue/semantic/semantic_extractor.h"

#include <utility>

namespace mapglue {

SemanticExtractor::SemanticExtractor(std::unique_ptr<Extractor> keypoints, const SemanticOptions& options)
    : keypoints_(std::move(keypoints)), encoder_(options) {}

std::string SemanticExtractor::Name() const {
  return keypoints_->Name() + "+mobilesam";
}

Features SemanticExtractor::Extract(const Image& image) {
  Features f = keypoints_->Extract(image);
  encoder_.Describe(image, &f);
  return f;
}

}  // namespace mapglue
