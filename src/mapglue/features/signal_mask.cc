#include "mapglue/features/signal_mask.h"

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"

namespace mapglue {

void SignalOptions::Check() const {
  Require(margin >= 0, "signal margin must be >= 0 px, got ", margin);
  Require(contrast_radius >= 0, "signal contrast radius must be >= 0 px, got ", contrast_radius);
  Require(std::isfinite(min_contrast) && min_contrast >= 0, "signal contrast floor must be >= 0, got ",
          min_contrast);
}

cv::Mat SignalMask(const Image& image, const SignalOptions& options) {
  options.Check();
  Require(!image.rgb.empty(), "SignalMask: empty image ", image.source);
  Require(image.valid.empty() || (image.valid.size() == image.size() && image.valid.type() == CV_8UC1),
          "SignalMask: the validity mask of ", image.source, " is not a CV_8UC1 mask of the image's size");
  const cv::Mat valid = image.Valid();

  // Away from the edges: erode the data with the image's outside counted as nodata, so a pixel is
  // kept only when every pixel within `margin` (Chebyshev distance) holds data.
  cv::Mat mask;
  if (options.margin > 0) {
    const int k = 2 * options.margin + 1;
    cv::erode(valid, mask, cv::getStructuringElement(cv::MORPH_RECT, {k, k}), {-1, -1}, 1, cv::BORDER_CONSTANT,
              cv::Scalar(0));
  } else {
    mask = valid.clone();
  }

  // Local standard deviation of the gray image over the data in each window, from the sums of v,
  // v g and v g^2 (v = 1 on data, 0 on nodata and outside the image). The sums are of integers,
  // exact in float up to a radius of 7 (and within 1e-7 beyond); the variance is formed in double,
  // where the difference of the two large terms keeps its precision.
  if (options.min_contrast > 0) {
    cv::Mat v, g;
    valid.convertTo(v, CV_32F, 1.0 / 255.0);
    image.Gray().convertTo(g, CV_32F);
    const cv::Mat vg = v.mul(g), vg2 = vg.mul(g);
    const int k = 2 * options.contrast_radius + 1;
    cv::Mat n, s1, s2;
    auto window_sum = [&](const cv::Mat& in, cv::Mat* out) {
      cv::boxFilter(in, *out, CV_32F, {k, k}, {-1, -1}, /*normalize=*/false, cv::BORDER_CONSTANT);
    };
    window_sum(v, &n);
    window_sum(vg, &s1);
    window_sum(vg2, &s2);
    // variance < floor^2  <=>  n s2 - s1^2 < floor^2 n^2 (n > 0).
    const double floor2 = options.min_contrast * options.min_contrast;
    for (int y = 0; y < mask.rows; ++y) {
      uchar* m = mask.ptr<uchar>(y);
      const float *pn = n.ptr<float>(y), *p1 = s1.ptr<float>(y), *p2 = s2.ptr<float>(y);
      for (int x = 0; x < mask.cols; ++x) {
        const double count = pn[x], sum = p1[x];
        if (count * p2[x] - sum * sum < floor2 * count * count) m[x] = 0;
      }
    }
  }
  return mask;
}

bool OnSignal(const cv::Mat& mask, const cv::Point2f& point) {
  const int x = static_cast<int>(std::lround(point.x)), y = static_cast<int>(std::lround(point.y));
  return x >= 0 && y >= 0 && x < mask.cols && y < mask.rows && mask.at<uchar>(y, x) != 0;
}

std::vector<int> OnSignalIndices(const cv::Mat& mask, const std::vector<cv::Point2f>& points) {
  std::vector<int> kept;
  for (size_t i = 0; i < points.size(); ++i)
    if (OnSignal(mask, points[i])) kept.push_back(static_cast<int>(i));
  return kept;
}

}  // namespace mapglue
