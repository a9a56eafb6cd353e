// One pair through a method: extract both images, match, estimate the homography; and the
// registration stages after the matcher (rotation search).
#pragma once

#include <vector>

#include "mapglue/geometry/estimator.h"
#include "mapglue/io/image.h"
#include "mapglue/pipeline/method.h"

namespace mapglue {

struct StageTimes {
  double extract0 = 0, extract1 = 0, match = 0, estimate = 0;  // seconds (sums over rotation candidates)
  double total() const { return extract0 + extract1 + match + estimate; }
};

// One hypothesis of the rotation search: image0 turned by angle_deg before matching.
struct RotationCandidate {
  double angle_deg = 0;
  int matches = 0, inliers = 0;
  double residual_px = 0;  // RMS over the inliers (0 when no homography was found)
  bool success = false;
};

struct PairResult {
  Features features0, features1;  // features0 of the winning rotation, keypoints in image0's pixels
  Matches matches;
  std::vector<cv::Point2f> points0, points1;  // [M] matched keypoints, pixels of the given images
  HomographyResult homography;                // H maps image0 pixels to image1 pixels
  StageTimes times;
  double rotation_deg = 0;                    // the winning rotation of image0 (0 without a search)
  std::vector<RotationCandidate> rotations;   // every candidate tried, in order (one without a search)
};

PairResult MatchPair(Method& method, const Image& image0, const Image& image1, const RansacOptions& ransac = {});

// The same from features already extracted (times.extract* are left at zero).
PairResult MatchFeatures(Method& method, Features features0, Features features1, const RansacOptions& ransac = {});

struct RegistrationOptions {
  // Rotation search: image0 is turned by k * 360 / rotations degrees (k = 0 .. rotations - 1,
  // counter-clockwise as displayed) about its centre, each copy matched against image1's features,
  // and the hypothesis with the most inliers wins (ties: the lower inlier residual). 1, 2, 4 or 8.
  int rotations = 1;
  RansacOptions ransac;
  void Check() const;
};

// Image0 turned by angle_deg counter-clockwise (as displayed) about its centre, on a canvas that
// holds all of it (multiples of 90 degrees are exact pixel permutations); *rotated_from_image
// maps image0's pixels to the result's.
Image RotateImage(const Image& image, double angle_deg, Homography* rotated_from_image);

// MatchFeatures over the rotation search: image0 is extracted once per candidate, image1's
// features are reused. The result is in image0's own pixels (the winning rotation composed into
// H, points0 and features0).
PairResult RegisterFeatures(Method& method, const Image& image0, const Features& features1,
                            const RegistrationOptions& options);

// Extracts image1 once and runs RegisterFeatures.
PairResult RegisterPair(Method& method, const Image& image0, const Image& image1, const RegistrationOptions& options);

}  // namespace mapglue
