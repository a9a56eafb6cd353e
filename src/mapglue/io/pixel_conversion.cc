// Pixel conversions of LoadImage (io/pixel_conversion.h).
#include "mapglue/io/pixel_conversion.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "mapglue/core/error.h"

namespace mapglue::pixels {

namespace {

// The value at quantile q of a sorted histogram with `offset` subtracted from bin indices.
double HistogramQuantile(const std::vector<uint64_t>& hist, uint64_t total, double q, double offset) {
  const uint64_t rank = static_cast<uint64_t>(std::llround(q * static_cast<double>(total - 1)));
  uint64_t cumulative = 0;
  for (size_t v = 0; v < hist.size(); ++v) {
    cumulative += hist[v];
    if (cumulative > rank) return static_cast<double>(v) - offset;
  }
  return static_cast<double>(hist.size() - 1) - offset;
}

// The 0.5 % and 99.5 % percentiles of all channels together, over the pixels that hold data
// (`valid` non-zero; every pixel when it is empty) and are finite.
void StretchRange(const cv::Mat& m, const cv::Mat& valid, double* lo, double* hi) {
  const int channels = m.channels();
  auto holds_data = [&](int y, int x) { return valid.empty() || valid.at<uchar>(y, x) != 0; };
  if (m.depth() == CV_16U || m.depth() == CV_16S) {
    const double offset = m.depth() == CV_16S ? 32768.0 : 0.0;
    std::vector<uint64_t> hist(65536, 0);
    uint64_t count = 0;
    for (int y = 0; y < m.rows; ++y) {
      for (int x = 0; x < m.cols; ++x) {
        if (!holds_data(y, x)) continue;
        for (int c = 0; c < channels; ++c) {
          const int i = x * channels + c;
          ++hist[m.depth() == CV_16U ? m.ptr<uint16_t>(y)[i] : m.ptr<int16_t>(y)[i] + 32768];
        }
        count += static_cast<uint64_t>(channels);
      }
    }
    if (count == 0) {
      *lo = *hi = 0;
      return;
    }
    *lo = HistogramQuantile(hist, count, 0.005, offset);
    *hi = HistogramQuantile(hist, count, 0.995, offset);
    return;
  }
  cv::Mat f = m;
  if (m.depth() != CV_32F && m.depth() != CV_64F) m.convertTo(f, CV_MAKETYPE(CV_32F, channels));
  // At most ~4M samples, taken with a regular stride: plenty for two percentiles.
  const size_t count = m.total() * static_cast<size_t>(channels);
  const size_t stride = std::max<size_t>(1, count / (size_t{1} << 22));
  std::vector<double> values;
  values.reserve(count / stride + 1);
  size_t index = 0;
  for (int y = 0; y < f.rows; ++y) {
    for (int i = 0; i < f.cols * channels; ++i, ++index) {
      if (index % stride != 0 || !holds_data(y, i / channels)) continue;
      const double v = f.depth() == CV_32F ? f.ptr<float>(y)[i] : f.ptr<double>(y)[i];
      if (std::isfinite(v)) values.push_back(v);
    }
  }
  if (values.empty()) {
    *lo = *hi = 0;
    return;
  }
  auto at = [&](double q) {
    const size_t k = static_cast<size_t>(std::llround(q * static_cast<double>(values.size() - 1)));
    std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(k), values.end());
    return values[k];
  };
  *lo = at(0.005);
  *hi = at(0.995);
}

}  // namespace

// 16-bit / float to 8 bit between the 0.5 % and 99.5 % percentiles of the pixels that hold data.
// A constant image becomes 0.
cv::Mat StretchTo8Bit(const cv::Mat& m, const cv::Mat& valid) {
  if (m.depth() == CV_8U) return m;
  double lo = 0, hi = 0;
  StretchRange(m, valid, &lo, &hi);
  const double scale = hi > lo ? 255.0 / (hi - lo) : 0.0;
  cv::Mat out;
  m.convertTo(out, CV_MAKETYPE(CV_8U, m.channels()), scale, -lo * scale);
  return out;
}

// 255 where every channel of a floating-point matrix is finite, 0 elsewhere; empty for integer
// matrices (always finite).
cv::Mat FiniteMask(const cv::Mat& m) {
  if (m.depth() != CV_32F && m.depth() != CV_64F) return cv::Mat();
  const double largest = m.depth() == CV_32F ? std::numeric_limits<float>::max() : std::numeric_limits<double>::max();
  cv::Mat all(m.size(), CV_8UC1, cv::Scalar(255));
  for (int c = 0; c < m.channels(); ++c) {
    cv::Mat channel, finite;
    cv::extractChannel(m, channel, c);
    // NaN compares false, so it is left out together with the infinities.
    cv::compare(cv::abs(channel), largest, finite, cv::CMP_LE);
    all &= finite;
  }
  return all;
}

// The alpha channel of a 2 (gray + alpha) or 4 channel (RGBA) matrix as a validity mask: 255
// where alpha > 0. Empty for 1 or 3 channels.
cv::Mat AlphaMask(const cv::Mat& m) {
  if (m.channels() != 2 && m.channels() != 4) return cv::Mat();
  cv::Mat alpha, valid;
  cv::extractChannel(m, alpha, m.channels() - 1);
  cv::compare(alpha, 0, valid, cv::CMP_GT);
  return valid;
}

// The intersection of two validity masks (empty: every pixel valid), itself empty when every
// pixel holds data.
cv::Mat BothValid(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat both = a.empty() ? b : b.empty() ? a : (a & b);
  if (!both.empty() && cv::countNonZero(both) == static_cast<int>(both.total())) return cv::Mat();
  return both;
}

// Any 1-4 channel matrix to 3-channel RGB of the same depth (alpha dropped, gray replicated).
cv::Mat ToRgb(const cv::Mat& m, bool bgr_order, const std::string& path) {
  cv::Mat rgb;
  switch (m.channels()) {
    // Gray replicated by merging (cvtColor has no signed 16-bit, which Int16 rasters are).
    case 1: cv::merge(std::vector<cv::Mat>{m, m, m}, rgb); break;
    case 2: {
      cv::Mat gray;
      cv::extractChannel(m, gray, 0);
      cv::merge(std::vector<cv::Mat>{gray, gray, gray}, rgb);
      break;
    }
    case 3:
      if (bgr_order) {
        cv::cvtColor(m, rgb, cv::COLOR_BGR2RGB);
      } else {
        rgb = m;
      }
      break;
    case 4: cv::cvtColor(m, rgb, bgr_order ? cv::COLOR_BGRA2RGB : cv::COLOR_RGBA2RGB); break;
    default: Fail(path, ": unsupported channel count ", m.channels(), " (supported: 1, 2, 3, 4)");
  }
  return rgb;
}

}  // namespace mapglue::pixels
