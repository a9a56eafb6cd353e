#include "mapglue/viz/draw.h"

#include <algorithm>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"

namespace mapglue {
namespace {

// 8-bit gray, RGB or RGBA -> RGB CV_8UC3 (a copy).
cv::Mat ToRgb(const cv::Mat& image, const char* name) {
  Require(!image.empty(), name, " is empty");
  Require(image.depth() == CV_8U, name, " must be 8-bit, got depth ", image.depth());
  cv::Mat out;
  switch (image.channels()) {
    case 1: cv::cvtColor(image, out, cv::COLOR_GRAY2RGB); break;
    case 3: out = image.clone(); break;
    case 4: cv::cvtColor(image, out, cv::COLOR_RGBA2RGB); break;
    default: Fail(name, " must have 1, 3 or 4 channels, got ", image.channels());
  }
  return out;
}

}  // namespace

cv::Mat DrawMatches(const cv::Mat& image0, const cv::Mat& image1, const std::vector<cv::Point2f>& points0,
                    const std::vector<cv::Point2f>& points1, const std::vector<bool>& inliers, bool draw_outliers) {
  Require(points0.size() == points1.size(), "DrawMatches: ", points0.size(), " points in image0 but ",
          points1.size(), " in image1");
  Require(inliers.empty() || inliers.size() == points0.size(), "DrawMatches: ", inliers.size(),
          " inlier flags for ", points0.size(), " matches");
  const cv::Mat rgb0 = ToRgb(image0, "image0"), rgb1 = ToRgb(image1, "image1");
  cv::Mat canvas(std::max(rgb0.rows, rgb1.rows), rgb0.cols + rgb1.cols, CV_8UC3, cv::Scalar::all(0));
  rgb0.copyTo(canvas(cv::Rect(0, 0, rgb0.cols, rgb0.rows)));
  rgb1.copyTo(canvas(cv::Rect(rgb0.cols, 0, rgb1.cols, rgb1.rows)));

  constexpr int kShift = 4;
  const auto fixed = [](cv::Point2f p) {
    return cv::Point(cvRound(p.x * (1 << kShift)), cvRound(p.y * (1 << kShift)));
  };
  const cv::Point2f offset(static_cast<float>(rgb0.cols), 0);
  const bool any_inlier = std::find(inliers.begin(), inliers.end(), true) != inliers.end();
  auto draw = [&](cv::Mat& target, bool inlier_pass, const cv::Scalar& color) {
    for (size_t i = 0; i < points0.size(); ++i) {
      if ((!inliers.empty() && inliers[i]) != inlier_pass) continue;
      const cv::Point a = fixed(points0[i]), b = fixed(points1[i] + offset);
      cv::line(target, a, b, color, 1, cv::LINE_AA, kShift);
      cv::circle(target, a, 2 << kShift, color, 1, cv::LINE_AA, kShift);
      cv::circle(target, b, 2 << kShift, color, 1, cv::LINE_AA, kShift);
    }
  };
  if (draw_outliers || !any_inlier) {
    // Faint: drawn on a copy, blended at 25 %.
    cv::Mat layer = canvas.clone();
    draw(layer, false, cv::Scalar(255, 40, 40));
    cv::addWeighted(layer, 0.25, canvas, 0.75, 0, canvas);
  }
  draw(canvas, true, cv::Scalar(40, 255, 40));
  return canvas;
}

cv::Mat CheckerboardOverlay(const cv::Mat& image0, const cv::Mat& image1, const Homography& H_1_from_0,
                            int tile) {
  Require(tile > 0, "CheckerboardOverlay: tile must be positive, got ", tile);
  Require(IsFinite(H_1_from_0), "CheckerboardOverlay: the homography is not finite or not invertible");
  const cv::Mat rgb0 = ToRgb(image0, "image0");
  cv::Mat out = ToRgb(image1, "image1");
  cv::Mat warped, valid;
  const cv::Mat h(H_1_from_0);
  cv::warpPerspective(rgb0, warped, h, out.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  cv::warpPerspective(cv::Mat(rgb0.size(), CV_8U, cv::Scalar(255)), valid, h, out.size(), cv::INTER_NEAREST,
                      cv::BORDER_CONSTANT, cv::Scalar(0));
  for (int y = 0; y < out.rows; ++y) {
    const cv::Vec3b* w = warped.ptr<cv::Vec3b>(y);
    const uchar* v = valid.ptr(y);
    cv::Vec3b* o = out.ptr<cv::Vec3b>(y);
    for (int x = 0; x < out.cols; ++x) {
      if (v[x] && (x / tile + y / tile) % 2 == 0) o[x] = w[x];
    }
  }
  return out;
}

}  // namespace mapglue
