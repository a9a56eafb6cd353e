#include "mapglue/align/structure.h"

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"

namespace mapglue {

int StructureGuard(double sigma, double blur) {
  return static_cast<int>(std::ceil(3.0 * (sigma + blur))) + 1;
}

cv::Mat StructureFeatures(const cv::Mat& image, double sigma, double blur) {
  Require(!image.empty(), "StructureFeatures: empty image");
  Require(image.channels() == 1 || image.channels() == 3, "StructureFeatures: expected a gray or RGB image, got ",
          image.channels(), " channels");
  cv::Mat gray;
  if (image.channels() == 3) {
    cv::cvtColor(image, gray, cv::COLOR_RGB2GRAY);
  } else {
    gray = image;
  }
  gray.convertTo(gray, CV_32F, 1.0 / 255.0);
  cv::GaussianBlur(gray, gray, cv::Size(), sigma);
  cv::Mat gx, gy;
  cv::Sobel(gray, gx, CV_32F, 1, 0, 3, 0.125);
  cv::Sobel(gray, gy, CV_32F, 0, 1, 3, 0.125);
  // Saturation scale: twice the mean gradient of the image, so that each modality's own strong
  // edges reach ~1 whatever its contrast.
  double sum = 0;
  for (int y = 0; y < gray.rows; ++y) {
    const float *px = gx.ptr<float>(y), *py = gy.ptr<float>(y);
    double row = 0;
    for (int x = 0; x < gray.cols; ++x) row += std::sqrt(px[x] * px[x] + py[x] * py[x]);
    sum += row;
  }
  const float c = static_cast<float>(2.0 * sum / static_cast<double>(gray.total()) + 1e-4);
  cv::Mat features(gray.size(), CV_32FC2);
  for (int y = 0; y < gray.rows; ++y) {
    const float *px = gx.ptr<float>(y), *py = gy.ptr<float>(y);
    cv::Vec2f* f = features.ptr<cv::Vec2f>(y);
    for (int x = 0; x < gray.cols; ++x) {
      const float mag = std::sqrt(px[x] * px[x] + py[x] * py[x]);
      // (cos 2t, sin 2t) * mag / (mag + c) with cos 2t = (gx^2 - gy^2) / mag^2, sin 2t = 2 gx gy / mag^2.
      const float w = mag > 1e-12f ? 1.0f / (mag * (mag + c)) : 0.0f;
      f[x][0] = (px[x] * px[x] - py[x] * py[x]) * w;
      f[x][1] = 2.0f * px[x] * py[x] * w;
    }
  }
  if (blur > 0) cv::GaussianBlur(features, features, cv::Size(), blur);
  return features;
}

double CornerShift(const Homography& a, const Homography& b, const cv::Size& size) {
  double sum = 0;
  for (const auto& p : Corners(size)) sum += cv::norm(Project(a, p) - Project(b, p));
  return sum / 4.0;
}

}  // namespace mapglue
