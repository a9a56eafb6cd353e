// In-memory images of any layout LoadImage reads (the Python module's arrays, a caller's cv::Mat).
#pragma once

#include <opencv2/core.hpp>
#include <string>

#include "mapglue/io/image.h"

namespace mapglue {

// Converts an in-memory image: 1 (gray), 2 (gray + alpha), 3 or 4 channels, 8/16-bit unsigned
// or 32-bit float; 16-bit and float are stretched to 8 bit as LoadImage stretches them. 3/4
// channels are in RGB(A) order, or BGR(A) when `bgr_order`. The pixels are copied. An alpha of 0
// and non-finite floats are nodata (Image::valid), as LoadImage marks them.
// Throws Error (naming `source`) for other depths or channel counts, or an empty image.
Image ImageFromMat(const cv::Mat& image, bool bgr_order = false, const std::string& source = "");

}  // namespace mapglue
