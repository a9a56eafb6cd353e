#include "mapglue/viz/draw.h"

#include <gtest/gtest.h>

#include "mapglue/core/error.h"

namespace mapglue {
namespace {

TEST(DrawMatches, CanvasHoldsBothImagesTopAligned) {
  const cv::Mat gray(50, 100, CV_8U, cv::Scalar(90));
  const cv::Mat rgb(70, 80, CV_8UC3, cv::Scalar(10, 20, 30));
  const cv::Mat canvas = DrawMatches(gray, rgb, {}, {}, {});
  EXPECT_EQ(canvas.type(), CV_8UC3);
  EXPECT_EQ(canvas.size(), cv::Size(180, 70));
  EXPECT_EQ(canvas.at<cv::Vec3b>(10, 10), cv::Vec3b(90, 90, 90));
  EXPECT_EQ(canvas.at<cv::Vec3b>(60, 10), cv::Vec3b(0, 0, 0));  // below the shorter image
  EXPECT_EQ(canvas.at<cv::Vec3b>(0, 100), cv::Vec3b(10, 20, 30));
  EXPECT_EQ(canvas.at<cv::Vec3b>(69, 179), cv::Vec3b(10, 20, 30));
}

TEST(DrawMatches, InliersClearOutliersFaintOrLeftOut) {
  const cv::Mat black(100, 100, CV_8UC3, cv::Scalar::all(0));
  // A horizontal inlier at y = 20, a horizontal outlier at y = 60, and a crossing pair.
  const std::vector<cv::Point2f> p0{{10, 20}, {10, 60}, {10, 80}, {10, 96}};
  const std::vector<cv::Point2f> p1{{90, 20}, {90, 60}, {90, 96}, {90, 80}};
  const std::vector<bool> flags{true, false, false, true};
  const cv::Vec3b green(40, 255, 40), faint_red(64, 10, 10);  // red blended at 25 % over black
  // Default: only the inliers.
  const cv::Mat canvas = DrawMatches(black, black, p0, p1, flags);
  EXPECT_LT(cv::norm(canvas.at<cv::Vec3b>(20, 100), green), 30);
  EXPECT_EQ(canvas.at<cv::Vec3b>(60, 100), cv::Vec3b(0, 0, 0));
  // With outliers: faint red under the inliers; where the diagonals cross, the inlier is on top.
  const cv::Mat all = DrawMatches(black, black, p0, p1, flags, true);
  EXPECT_LT(cv::norm(all.at<cv::Vec3b>(60, 100), faint_red), 20);
  EXPECT_LT(cv::norm(all.at<cv::Vec3b>(20, 100), green), 30);
  const cv::Vec3b cross = all.at<cv::Vec3b>(88, 100);
  EXPECT_GT(cross[1], 150);
  EXPECT_LT(cross[0], 90);
  // No inlier at all: the matches are drawn faint red.
  const cv::Mat none = DrawMatches(black, black, p0, p1, {});
  EXPECT_LT(cv::norm(none.at<cv::Vec3b>(20, 100), faint_red), 20);
}

TEST(DrawMatches, RejectsMismatchedSizes) {
  const cv::Mat img(10, 10, CV_8U, cv::Scalar(0));
  EXPECT_THROW(DrawMatches(img, img, {{1, 1}, {2, 2}}, {{1, 1}}, {}), Error);
  EXPECT_THROW(DrawMatches(img, img, {{1, 1}, {2, 2}}, {{1, 1}, {2, 2}}, {true}), Error);
  EXPECT_THROW(DrawMatches(cv::Mat(), img, {}, {}, {}), Error);
}

TEST(DrawCheckerboard, SquaresAlternateAtTileBoundaries) {
  const cv::Mat black(150, 200, CV_8U, cv::Scalar(0));
  const cv::Mat white(150, 200, CV_8UC3, cv::Scalar::all(255));
  const int tile = 32;
  const cv::Mat out = CheckerboardOverlay(black, white, Homography::eye(), tile);
  ASSERT_EQ(out.size(), white.size());
  ASSERT_EQ(out.type(), CV_8UC3);
  int wrong = 0;
  for (int y = 0; y < out.rows; ++y) {
    for (int x = 0; x < out.cols; ++x) {
      const uchar expected = (x / tile + y / tile) % 2 == 0 ? 0 : 255;
      wrong += out.at<cv::Vec3b>(y, x) != cv::Vec3b(expected, expected, expected);
    }
  }
  EXPECT_EQ(wrong, 0);
  EXPECT_EQ(out.at<cv::Vec3b>(0, 31)[0], 0);
  EXPECT_EQ(out.at<cv::Vec3b>(0, 32)[0], 255);
  EXPECT_EQ(out.at<cv::Vec3b>(32, 32)[0], 0);
}

TEST(DrawCheckerboard, TranslationMovesContent) {
  cv::Mat image0(120, 150, CV_8U, cv::Scalar(0));
  image0(cv::Rect(50, 50, 10, 10)).setTo(255);
  const cv::Mat image1(120, 150, CV_8UC3, cv::Scalar(100, 110, 120));
  // One huge tile: image0 wherever the warp has data, image1 elsewhere.
  const cv::Mat out = CheckerboardOverlay(image0, image1, Translation(30, 40), 1000);
  EXPECT_EQ(out.at<cv::Vec3b>(95, 85), cv::Vec3b(255, 255, 255));  // (55, 55) + (30, 40)
  EXPECT_EQ(out.at<cv::Vec3b>(55, 55), cv::Vec3b(0, 0, 0)) << "the square must have moved";
  EXPECT_EQ(out.at<cv::Vec3b>(45, 35), cv::Vec3b(0, 0, 0));      // (5, 5) + (30, 40)
  EXPECT_EQ(out.at<cv::Vec3b>(5, 5), cv::Vec3b(100, 110, 120));  // no data there
  EXPECT_EQ(out.at<cv::Vec3b>(100, 10), cv::Vec3b(100, 110, 120));
  EXPECT_THROW(CheckerboardOverlay(image0, image1, Homography::eye(), 0), Error);
}

}  // namespace
}  // namespace mapglue
