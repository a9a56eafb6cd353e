#include "mapglue/pipeline/pipeline.h"

#include <utility>

#include "mapglue/core/error.h"
#include "mapglue/core/timer.h"

namespace mapglue {

PairResult MatchPair(Method& method, const Image& image0, const Image& image1, const RansacOptions& ransac) {
  Features f0, f1;
  const double t0 = TimeSeconds([&] { f0 = method.extractor().Extract(image0); });
  const double t1 = TimeSeconds([&] { f1 = method.extractor().Extract(image1); });
  PairResult r = MatchFeatures(method, std::move(f0), std::move(f1), ransac);
  r.times.extract0 = t0;
  r.times.extract1 = t1;
  return r;
}

PairResult MatchFeatures(Method& method, Features features0, Features features1, const RansacOptions& ransac) {
  PairResult r;
  r.features0 = std::move(features0);
  r.features1 = std::move(features1);
  r.times.match = TimeSeconds([&] { r.matches = method.matcher().Match(r.features0, r.features1); });
  for (size_t i = 0; i < r.matches.size(); ++i) {
    const int a = r.matches.indices0[i], b = r.matches.indices1[i];
    Require(a >= 0 && a < static_cast<int>(r.features0.size()) && b >= 0 && b < static_cast<int>(r.features1.size()),
            method.name(), ": matcher returned an index out of range");
    r.points0.push_back(r.features0.keypoints[a]);
    r.points1.push_back(r.features1.keypoints[b]);
  }
  r.times.estimate = TimeSeconds([&] { r.homography = EstimateHomography(r.points0, r.points1, ransac); });
  return r;
}

}  // namespace mapglue
