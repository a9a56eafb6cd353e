// Where an image has signal, and so where keypoints may come from: the one rule every extractor
// (SuperPoint/SES, SIFT, ORB, AKAZE) applies to its keypoints.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "mapglue/io/image.h"

namespace mapglue {

struct SignalOptions {
  // Keypoints stay at least this many px clear of the image's edges and of nodata (Image::valid):
  // a detector answers the step into padding or fill there, not the scene.
  int margin = 4;
  // A pixel is flat, and gets no keypoint, when the standard deviation of the gray image (0-255)
  // over the (2 contrast_radius + 1)^2 window around it (nodata left out) is below min_contrast.
  // An absolute floor, unlike SES's G_norm (relative to the image's own strongest gradient): a
  // black or constant image, black fill and the inside of a flat map fill have no keypoints. Low
  // enough that JPEG noise alone (std about 0.5) is flat while a step of 4-5 gray levels between
  // two fills has signal across the whole window; the window spans the learned detector's 8 px
  // cell around its keypoint (placed anywhere in the cell), so a keypoint beside an edge stays.
  int contrast_radius = 8;
  double min_contrast = 1.0;
  void Check() const;
};

// CV_8UC1 of the image's size: 255 where keypoints may be (data, not flat, away from the edges of
// the image and of nodata), 0 elsewhere.
cv::Mat SignalMask(const Image& image, const SignalOptions& options = {});

// Whether the point (pixel coordinates, pixel centres at integers) lies on the mask: its nearest
// pixel is non-zero. False outside the mask.
bool OnSignal(const cv::Mat& mask, const cv::Point2f& point);

// The indices of the points that lie on the mask, in order.
std::vector<int> OnSignalIndices(const cv::Mat& mask, const std::vector<cv::Point2f>& points);

}  // namespace mapglue
