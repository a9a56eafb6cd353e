// Pictures for people: match drawings and registration overlays.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "mapglue/geometry/homography.h"

namespace mapglue {

// image0 and image1 side by side (RGB, CV_8UC3), one line per match: green for inliers, red for
// the rest. `inliers` may be empty (all drawn red).
cv::Mat DrawMatches(const cv::Mat& image0, const cv::Mat& image1, const std::vector<cv::Point2f>& points0,
                    const std::vector<cv::Point2f>& points1, const std::vector<bool>& inliers);

// image0 warped into image1's frame by H_1_from_0, shown as a checkerboard with image1
// (squares of `tile` px). Output has image1's size.
cv::Mat CheckerboardOverlay(const cv::Mat& image0, const cv::Mat& image1, const Homography& H_1_from_0,
                            int tile = 64);

}  // namespace mapglue
