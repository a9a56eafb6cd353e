#include <torch/torch.h>

#include "mapglue/semantic/preprocess.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "mapglue/core/error.h"

namespace mapglue {

namespace {

constexpr int kPrecisionBits = 32 - 8 - 2;  // Pillow's PRECISION_BITS for 8-bit images

// Per output index: the first input index, the number of taps and their fixed-point weights.
struct Coefficients {
  int taps = 0;                // stride of `weights`
  std::vector<int> first, count;
  std::vector<int> weights;    // [out, taps]
};

// Pillow's precompute_coeffs + normalize_coeffs_8bpc with the bilinear (triangle) filter.
Coefficients Precompute(int in_size, int out_size) {
  const double scale = static_cast<double>(in_size) / out_size;
  const double filter_scale = std::max(scale, 1.0);
  const double support = 1.0 * filter_scale;
  Coefficients c;
  c.taps = static_cast<int>(std::ceil(support)) * 2 + 1;
  c.first.resize(out_size);
  c.count.resize(out_size);
  c.weights.assign(static_cast<size_t>(out_size) * c.taps, 0);
  std::vector<double> w(c.taps);
  const double inverse_scale = 1.0 / filter_scale;  // Pillow multiplies by the reciprocal
  for (int xx = 0; xx < out_size; ++xx) {
    const double center = (xx + 0.5) * scale;
    int xmin = static_cast<int>(center - support + 0.5);  // C truncation, as Pillow
    if (xmin < 0) xmin = 0;
    int xmax = static_cast<int>(center + support + 0.5);
    if (xmax > in_size) xmax = in_size;
    xmax -= xmin;
    double sum = 0.0;
    for (int x = 0; x < xmax; ++x) {
      const double t = std::abs((x + xmin - center + 0.5) * inverse_scale);
      w[x] = t < 1.0 ? 1.0 - t : 0.0;
      sum += w[x];
    }
    for (int x = 0; x < xmax; ++x) {
      if (sum != 0.0) w[x] /= sum;
      const double fixed = w[x] * (1 << kPrecisionBits);
      c.weights[static_cast<size_t>(xx) * c.taps + x] = static_cast<int>(fixed < 0 ? fixed - 0.5 : fixed + 0.5);
    }
    c.first[xx] = xmin;
    c.count[xx] = xmax;
  }
  return c;
}

uchar Clip8(int value) {
  if (value >= (1 << kPrecisionBits << 8)) return 255;
  if (value <= 0) return 0;
  return static_cast<uchar>(value >> kPrecisionBits);
}

cv::Mat ResampleHorizontal(const cv::Mat& src, int out_width) {
  const int channels = src.channels();
  const Coefficients c = Precompute(src.cols, out_width);
  cv::Mat dst(src.rows, out_width, src.type());
  for (int y = 0; y < src.rows; ++y) {
    const uchar* in = src.ptr<uchar>(y);
    uchar* out = dst.ptr<uchar>(y);
    for (int xx = 0; xx < out_width; ++xx) {
      const int* k = &c.weights[static_cast<size_t>(xx) * c.taps];
      for (int ch = 0; ch < channels; ++ch) {
        int sum = 1 << (kPrecisionBits - 1);
        for (int x = 0; x < c.count[xx]; ++x) sum += in[(c.first[xx] + x) * channels + ch] * k[x];
        out[xx * channels + ch] = Clip8(sum);
      }
    }
  }
  return dst;
}

cv::Mat ResampleVertical(const cv::Mat& src, int out_height) {
  const int row = src.cols * src.channels();
  const Coefficients c = Precompute(src.rows, out_height);
  cv::Mat dst(out_height, src.cols, src.type());
  std::vector<int> sum(row);
  for (int yy = 0; yy < out_height; ++yy) {
    const int* k = &c.weights[static_cast<size_t>(yy) * c.taps];
    std::fill(sum.begin(), sum.end(), 1 << (kPrecisionBits - 1));
    for (int y = 0; y < c.count[yy]; ++y) {
      const uchar* in = src.ptr<uchar>(c.first[yy] + y);
      for (int i = 0; i < row; ++i) sum[i] += in[i] * k[y];
    }
    uchar* out = dst.ptr<uchar>(yy);
    for (int i = 0; i < row; ++i) out[i] = Clip8(sum[i]);
  }
  return dst;
}

}  // namespace

cv::Size SamResizeShape(cv::Size size, int long_side) {
  Require(size.width > 0 && size.height > 0, "cannot resize an empty image");
  const double scale = long_side * 1.0 / std::max(size.width, size.height);
  return {static_cast<int>(size.width * scale + 0.5), static_cast<int>(size.height * scale + 0.5)};
}

cv::Mat ResizePilBilinear(const cv::Mat& src, cv::Size size) {
  Require(src.depth() == CV_8U && src.channels() >= 1 && src.channels() <= 4,
          "ResizePilBilinear: expected an 8-bit image with 1 to 4 channels");
  Require(!src.empty() && size.width > 0 && size.height > 0, "ResizePilBilinear: empty input or output size");
  // Pillow skips a pass whose size does not change (its weights would be the identity anyway).
  cv::Mat out = src;
  if (size.width != src.cols) out = ResampleHorizontal(out, size.width);
  if (size.height != src.rows) out = ResampleVertical(out, size.height);
  return out.data == src.data ? src.clone() : out;
}

torch::Tensor SamNormalizeAndPad(const cv::Mat& rgb, int side) {
  Require(rgb.type() == CV_8UC3, "SamNormalizeAndPad: expected an 8-bit RGB image");
  Require(rgb.cols <= side && rgb.rows <= side, "SamNormalizeAndPad: image ", rgb.cols, "x", rgb.rows,
          " is larger than the ", side, "x", side, " canvas");
  const cv::Mat c = rgb.isContinuous() ? rgb : rgb.clone();
  const torch::Tensor u8 =
      torch::from_blob(const_cast<uchar*>(c.ptr<uchar>()), {c.rows, c.cols, 3}, torch::kUInt8).permute({2, 0, 1});
  // As sam.preprocess: u8 - float32 mean, then a true division by the float32 std (same kernels).
  const torch::Tensor mean = torch::tensor({123.675f, 116.28f, 103.53f}).view({3, 1, 1});
  const torch::Tensor std = torch::tensor({58.395f, 57.12f, 57.375f}).view({3, 1, 1});
  const torch::Tensor x = ((u8.unsqueeze(0) - mean) / std).contiguous();
  return torch::constant_pad_nd(x, {0, side - c.cols, 0, side - c.rows}, 0.0);
}

torch::Tensor SamPreprocess(const cv::Mat& rgb, int side, cv::Size* resized) {
  Require(rgb.type() == CV_8UC3 && !rgb.empty(), "SamPreprocess: expected a non-empty 8-bit RGB image");
  const cv::Size size = SamResizeShape(rgb.size(), side);
  if (resized) *resized = size;
  return SamNormalizeAndPad(ResizePilBilinear(rgb, size), side);
}

}  // namespace mapglue
