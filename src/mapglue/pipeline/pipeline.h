// One pair through a method: extract both images, match, estimate the homography.
#pragma once

#include <vector>

#include "mapglue/geometry/estimator.h"
#include "mapglue/io/image.h"
#include "mapglue/pipeline/method.h"

namespace mapglue {

struct StageTimes {
  double extract0 = 0, extract1 = 0, match = 0, estimate = 0;  // seconds
  double total() const { return extract0 + extract1 + match + estimate; }
};

struct PairResult {
  Features features0, features1;
  Matches matches;
  std::vector<cv::Point2f> points0, points1;  // [M] matched keypoints, pixels of the given images
  HomographyResult homography;                // H maps image0 pixels to image1 pixels
  StageTimes times;
};

PairResult MatchPair(Method& method, const Image& image0, const Image& image1, const RansacOptions& ransac = {});

// The same from features already extracted (times.extract* are left at zero).
PairResult MatchFeatures(Method& method, Features features0, Features features1, const RansacOptions& ransac = {});

}  // namespace mapglue
