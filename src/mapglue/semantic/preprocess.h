// MobileSAM's image preprocessing: ResizeLongestSide(1024) with Pillow's bilinear filter, then
// (x - mean) / std and zero padding at the bottom and right to a square canvas.
#pragma once

#include <torch/torch.h>

#include <opencv2/core.hpp>

namespace mapglue {

// MobileSAM's get_preprocess_shape: scale = long_side / max(h, w), new = int(old * scale + 0.5).
cv::Size SamResizeShape(cv::Size size, int long_side = 1024);

// Pillow's Image.resize(..., BILINEAR) on 8-bit images (libImaging/Resample.c): separable, horizontal
// pass first, 22-bit fixed-point weights, the intermediate image rounded to uint8. Triangle filter
// widened by the scale when downsampling. Bit-exact with Pillow 9.4. src: CV_8UC1/3/4.
cv::Mat ResizePilBilinear(const cv::Mat& src, cv::Size size);

// (float(rgb) - mean) / std per channel in float32 (mean 123.675, 116.28, 103.53; std 58.395, 57.12,
// 57.375), zero-padded at the bottom/right to side x side. rgb: CV_8UC3 RGB, at most side x side.
// Returns [1, 3, side, side] float32.
torch::Tensor SamNormalizeAndPad(const cv::Mat& rgb, int side = 1024);

// The whole preprocessing of an RGB image; `resized` (when non-null) gets the resized size.
// Returns [1, 3, side, side] float32.
torch::Tensor SamPreprocess(const cv::Mat& rgb, int side = 1024, cv::Size* resized = nullptr);

}  // namespace mapglue
