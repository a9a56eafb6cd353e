#include "mapglue/matcher/nearest_neighbour.h"

#include <opencv2/features2d.hpp>

#include "mapglue/core/error.h"

namespace mapglue {

void NearestNeighbourOptions::Check() const {
  Require(ratio >= 0 && ratio <= 1, "ratio test value must be in [0, 1] (0 = off), got ", ratio);
}

namespace {

class NearestNeighbourMatcher : public Matcher {
 public:
  explicit NearestNeighbourMatcher(const NearestNeighbourOptions& options) : options_(options) { options.Check(); }

  std::string Name() const override { return options_.mutual ? "mnn" : "nn"; }

  Matches Match(const Features& f0, const Features& f1) override {
    Matches m;
    if (f0.size() == 0 || f1.size() == 0) return m;
    Require(f0.descriptors.type() == f1.descriptors.type() && f0.descriptors.cols == f1.descriptors.cols,
            "cannot match descriptors of different types or lengths");
    cv::BFMatcher matcher(f0.binary() ? cv::NORM_HAMMING : cv::NORM_L2);
    std::vector<std::vector<cv::DMatch>> knn;
    matcher.knnMatch(f0.descriptors, f1.descriptors, knn, 2);
    std::vector<int> best_of_1;
    if (options_.mutual) {
      std::vector<cv::DMatch> back;
      matcher.match(f1.descriptors, f0.descriptors, back);
      best_of_1.assign(f1.size(), -1);
      for (const auto& d : back) best_of_1[d.queryIdx] = d.trainIdx;
    }
    for (const auto& candidates : knn) {
      if (candidates.empty()) continue;
      const cv::DMatch& best = candidates[0];
      float score = 1.0f;
      if (candidates.size() > 1 && candidates[1].distance > 0) {
        const float r = best.distance / candidates[1].distance;
        if (options_.ratio > 0 && r >= options_.ratio) continue;
        score = 1.0f - r;
      }
      if (options_.mutual && best_of_1[best.trainIdx] != best.queryIdx) continue;
      m.indices0.push_back(best.queryIdx);
      m.indices1.push_back(best.trainIdx);
      m.scores.push_back(score);
    }
    return m;
  }

 private:
  NearestNeighbourOptions options_;
};

}  // namespace

std::unique_ptr<Matcher> MakeNearestNeighbourMatcher(const NearestNeighbourOptions& options) {
  return std::make_unique<NearestNeighbourMatcher>(options);
}

}  // namespace mapglue
