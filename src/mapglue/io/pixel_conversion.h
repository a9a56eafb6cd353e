// The pixel conversions LoadImage applies to what OpenCV or GDAL decoded: bands to RGB, 16-bit
// and float to 8 bit, validity masks from alpha and non-finite values (not installed API).
#pragma once

#include <opencv2/core.hpp>
#include <string>

namespace mapglue::pixels {

// 16-bit / float to 8 bit between the 0.5 % and 99.5 % percentiles of the pixels that hold data.
// A constant image becomes 0.
cv::Mat StretchTo8Bit(const cv::Mat& m, const cv::Mat& valid = cv::Mat());

// 255 where every channel of a floating-point matrix is finite, 0 elsewhere; empty for integer
// matrices (always finite).
cv::Mat FiniteMask(const cv::Mat& m);

// The alpha channel of a 2 (gray + alpha) or 4 channel (RGBA) matrix as a validity mask: 255
// where alpha > 0. Empty for 1 or 3 channels.
cv::Mat AlphaMask(const cv::Mat& m);

// The intersection of two validity masks (empty: every pixel valid), itself empty when every
// pixel holds data.
cv::Mat BothValid(const cv::Mat& a, const cv::Mat& b);

// Any 1-4 channel matrix to 3-channel RGB of the same depth (alpha dropped, gray replicated).
cv::Mat ToRgb(const cv::Mat& m, bool bgr_order, const std::string& path);

}  // namespace mapglue::pixels
