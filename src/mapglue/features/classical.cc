#include "mapglue/features/classical.h"

#include <algorithm>
#include <opencv2/features2d.hpp>

#include "mapglue/core/error.h"
#include "mapglue/features/signal_mask.h"

namespace mapglue {

void ClassicalOptions::Check() const {
  Require(max_keypoints > 0, "max keypoints must be > 0, got ", max_keypoints);
}

namespace {

class ClassicalExtractor : public Extractor {
 public:
  explicit ClassicalExtractor(const ClassicalOptions& options) : options_(options) {
    options.Check();
    switch (options.kind) {
      case ClassicalKind::kSift:
        name_ = "sift";
        // Unlimited here, cut to the budget in Extract: OpenCV's SIFT keeps its best before it
        // applies a mask, so a limit here would spend the budget on masked-out points.
        detector_ = cv::SIFT::create(0);
        break;
      case ClassicalKind::kOrb:
        name_ = "orb";
        detector_ = cv::ORB::create(options.max_keypoints);
        break;
      case ClassicalKind::kAkaze:
        name_ = "akaze";
        detector_ = cv::AKAZE::create();
        break;
    }
  }

  std::string Name() const override { return name_; }

  Features Extract(const Image& image) override {
    Require(!image.rgb.empty(), name_, ": empty image");
    const cv::Mat gray = image.Gray();
    // Only where the image has signal (SignalMask): the detectors take it as their mask, which
    // also keeps the budget below for those keypoints; the filter after it holds the rule exactly
    // (ORB applies its mask on scaled pyramid levels).
    const cv::Mat signal = SignalMask(image);
    std::vector<cv::KeyPoint> keypoints;
    detector_->detect(gray, keypoints, signal);
    keypoints.erase(std::remove_if(keypoints.begin(), keypoints.end(),
                                   [&](const cv::KeyPoint& kp) { return !OnSignal(signal, kp.pt); }),
                    keypoints.end());
    // The strongest within the budget (SIFT and AKAZE have no limit of their own here; ties and
    // SIFT's several orientations may leave more than asked).
    cv::KeyPointsFilter::retainBest(keypoints, options_.max_keypoints);
    if (static_cast<int>(keypoints.size()) > options_.max_keypoints) keypoints.resize(options_.max_keypoints);
    Features f;
    f.image_size = image.size();
    detector_->compute(gray, keypoints, f.descriptors);
    for (const auto& kp : keypoints) {
      f.keypoints.push_back(kp.pt);
      f.scores.push_back(kp.response);
    }
    if (f.descriptors.empty()) f.descriptors = cv::Mat(0, detector_->descriptorSize(), detector_->descriptorType());
    return f;
  }

 private:
  ClassicalOptions options_;
  std::string name_;
  cv::Ptr<cv::Feature2D> detector_;
};

}  // namespace

std::unique_ptr<Extractor> MakeClassicalExtractor(const ClassicalOptions& options) {
  return std::make_unique<ClassicalExtractor>(options);
}

}  // namespace mapglue
