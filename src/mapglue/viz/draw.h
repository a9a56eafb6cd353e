// Pictures for people: match drawings and registration overlays.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "mapglue/geometry/homography.h"

namespace mapglue {

// image0 and image1 side by side (RGB, CV_8UC3), one line per inlier (green, on top). Outliers
// are left out unless `draw_outliers`, and then drawn faint red (blended at 25 %) under the
// inliers; every keypoint of a drawn match gets a small circle. When no match is an inlier
// (`inliers` empty or all false) the matches are drawn faint red, so the picture still shows
// what the matcher found.
cv::Mat DrawMatches(const cv::Mat& image0, const cv::Mat& image1, const std::vector<cv::Point2f>& points0,
                    const std::vector<cv::Point2f>& points1, const std::vector<bool>& inliers,
                    bool draw_outliers = false);

// image0 warped into image1's frame by H_1_from_0, shown as a checkerboard with image1
// (squares of `tile` px). Output has image1's size.
cv::Mat CheckerboardOverlay(const cv::Mat& image0, const cv::Mat& image1, const Homography& H_1_from_0,
                            int tile = 64);

}  // namespace mapglue
