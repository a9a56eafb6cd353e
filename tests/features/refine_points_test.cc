#include "mapglue/features/refine_points.h"

#include "mapglue/features/fine_refine.h"

#include "mapglue/core/error.h"

#include <gtest/gtest.h>

#include <cmath>

namespace mapglue {
namespace {

// SampleDescriptors' cell-to-pixel convention for an n-cell row (features/superpoint.h).
double CellPixel(double c, int n) {
  return 3.5 + c * (8.0 * n - 4.5) / (n - 1);
}

// image1: a 12 x 10 cell map whose similarity to image0's one descriptor e0 is exactly
// 1 - 0.05 ((x - px)^2 + (y - py)^2) at cell (x, y): its peak is at cell (px, py). A network
// scale of 0.5 (the image was halved before extraction) is undone on the way back.
struct Scene {
  Features f0, f1;
  Matches m;
};
Scene Peaked(double px, double py, cv::Point2f keypoint1) {
  Scene s;
  const int w = 12, h = 10;
  s.f0.keypoints = {{100, 100}};
  s.f0.descriptors = (cv::Mat_<float>(1, 3) << 1, 0, 0);
  s.f1.keypoints = {keypoint1};
  s.f1.descriptors = (cv::Mat_<float>(1, 3) << 1, 0, 0);
  s.f1.cells = cv::Size(w, h);
  s.f1.dense_scale = cv::Point2d(0.5, 0.5);
  s.f1.dense.create(w * h, 3, CV_32F);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const double sim = 1 - 0.05 * ((x - px) * (x - px) + (y - py) * (y - py));
      float* row = s.f1.dense.ptr<float>(y * w + x);
      row[0] = static_cast<float>(sim), row[1] = static_cast<float>(std::sqrt(std::max(0.0, 1 - sim * sim))),
      row[2] = 0;
    }
  s.m.indices0 = {0}, s.m.indices1 = {0}, s.m.scores = {1};
  return s;
}
// Image pixel of cell coordinates (cx, cy) at scale 0.5.
cv::Point2d ImagePixel(double cx, double cy) {
  return {(CellPixel(cx, 12) + 0.5) / 0.5 - 0.5, (CellPixel(cy, 10) + 0.5) / 0.5 - 0.5};
}

TEST(RefineMatchPoints, MovesAPointToTheSubCellPeakOfItsDescriptorSimilarity) {
  const cv::Point2d start = ImagePixel(5.0, 4.0);
  Scene s = Peaked(5.3, 3.8, cv::Point2f(static_cast<float>(start.x + 3), static_cast<float>(start.y - 2)));
  std::vector<cv::Point2f> points1 = s.f1.keypoints;
  const PointRefinementStats stats = RefineMatchPoints(s.f0, s.f1, s.m, &points1);
  const cv::Point2d expected = ImagePixel(5.3, 3.8);
  EXPECT_NEAR(points1[0].x, expected.x, 0.05);
  EXPECT_NEAR(points1[0].y, expected.y, 0.05);
  EXPECT_EQ(stats.refined, 1);
}

TEST(RefineMatchPoints, MovesAtMostTheAllowedCellsAndKeepsPointsWithoutAPeak) {
  // The peak two cells away: the point moves one cell towards it, no further.
  const cv::Point2d start = ImagePixel(5.0, 4.0);
  Scene far = Peaked(7.0, 4.0, cv::Point2f(static_cast<float>(start.x), static_cast<float>(start.y)));
  std::vector<cv::Point2f> points1 = far.f1.keypoints;
  RefineMatchPoints(far.f0, far.f1, far.m, &points1, 1.0);
  EXPECT_NEAR(points1[0].x, ImagePixel(6.0, 4.0).x, 0.05);
  EXPECT_NEAR(points1[0].y, start.y, 0.05);
  // Flat similarities (no peak): nothing moves.
  Scene flat = Peaked(5.0, 4.0, cv::Point2f(static_cast<float>(start.x + 3), static_cast<float>(start.y)));
  for (int r = 0; r < flat.f1.dense.rows; ++r) flat.f1.dense.row(r) = cv::Scalar(0.5, std::sqrt(0.75), 0);
  points1 = flat.f1.keypoints;
  EXPECT_EQ(RefineMatchPoints(flat.f0, flat.f1, flat.m, &points1).refined, 0);
  EXPECT_EQ(points1[0], flat.f1.keypoints[0]);
  // Without a dense map (a classical method) nothing changes either.
  Scene none = Peaked(5.3, 3.8, cv::Point2f(static_cast<float>(start.x), static_cast<float>(start.y)));
  none.f1.dense = cv::Mat();
  points1 = none.f1.keypoints;
  EXPECT_EQ(RefineMatchPoints(none.f0, none.f1, none.m, &points1).refined, 0);
  EXPECT_EQ(points1[0], none.f1.keypoints[0]);
}

}  // namespace
}  // namespace mapglue

namespace mapglue {
namespace {

// A fine map of 2 channels over a 30 x 20 network input that is 0 but for 30 in channel 0 at
// network pixel (x, y).
cv::Mat FineWithPeak(int x, int y) {
  cv::Mat m = cv::Mat::zeros(2, 30 * 20, CV_32F);
  m.at<float>(0, y * 30 + x) = 30;
  return m;
}

TEST(RefineMatchesFine, MovesEachPointToWhereImage0sFeatureIsInItsWindow) {
  // Both images were halved before extraction (network pixel n is image pixel 2 n + 0.5).
  Features f0, f1;
  for (Features* f : {&f0, &f1}) f->dense_scale = cv::Point2d(0.5, 0.5), f->fine_size = cv::Size(30, 20);
  f0.keypoints = {{20.5f, 16.5f}};  // network (10, 8), where image0's feature is
  f0.fine = FineWithPeak(10, 8);
  f1.keypoints = {{24.5f, 14.5f}};  // network (12, 7); the feature is at (14, 5)
  f1.fine = FineWithPeak(14, 5);
  std::vector<cv::Point2f> points1 = f1.keypoints;
  ASSERT_TRUE(RefineMatchesFine(f0, f1, f0.keypoints, &points1));
  EXPECT_NEAR(points1[0].x, 28.5, 1e-3);
  EXPECT_NEAR(points1[0].y, 10.5, 1e-3);
  // The window is centred on the point as given (a coarser refinement's result), not on the
  // keypoint: from network (22, 7) the window spans x 15-29, the feature at x 14 is outside it,
  // the similarity is flat there and the point stays (from the keypoint it would reach x 14).
  points1 = {{44.5f, 14.5f}};
  ASSERT_TRUE(RefineMatchesFine(f0, f1, f0.keypoints, &points1));
  EXPECT_NEAR(points1[0].x, 44.5, 1e-3);
  EXPECT_NEAR(points1[0].y, 14.5, 1e-3);
  // Without fine maps (a model without the head) nothing moves.
  Features plain1 = f1;
  plain1.fine.release();
  points1 = f1.keypoints;
  EXPECT_FALSE(RefineMatchesFine(f0, plain1, f0.keypoints, &points1));
  EXPECT_EQ(points1[0], f1.keypoints[0]);
}

TEST(RefineMatchesFine, MovesBySoftmaxAtTheFeaturesTemperature) {
  // A weak similarity, 0.1 at one pixel of the window and 0 at the other 224: at temperature t the
  // point moves by that pixel's step s times (e^(0.1 / t) - 1) / (e^(0.1 / t) + 224) (its own
  // probability, less the others' equal share of -s: the window's steps sum to zero).
  Features f0, f1;
  for (Features* f : {&f0, &f1}) f->dense_scale = cv::Point2d(0.5, 0.5), f->fine_size = cv::Size(30, 20);
  f0.keypoints = {{20.5f, 16.5f}};  // network (10, 8)
  f0.fine = FineWithPeak(10, 8) / 30;
  f1.keypoints = {{24.5f, 14.5f}};  // network (12, 7); the similar pixel is 2 right, 2 up
  f1.fine = FineWithPeak(14, 5) / 300;
  for (const double t : {0.1, 0.02}) {
    f1.fine_temperature = t;
    std::vector<cv::Point2f> points1 = f1.keypoints;
    ASSERT_TRUE(RefineMatchesFine(f0, f1, f0.keypoints, &points1));
    const double p = (std::exp(0.1 / t) - 1) / (std::exp(0.1 / t) + 224);
    EXPECT_NEAR(points1[0].x, 24.5 + 2 * 2 * p, 1e-4) << "temperature " << t;  // 2 network px = 4 image px
    EXPECT_NEAR(points1[0].y, 14.5 - 2 * 2 * p, 1e-4) << "temperature " << t;
  }
  f1.fine_temperature = 0;
  std::vector<cv::Point2f> points1 = f1.keypoints;
  EXPECT_THROW(RefineMatchesFine(f0, f1, f0.keypoints, &points1), Error);
}

TEST(RefineMatchesFine, BothWaysMovesEachImagesPointHalfWayAndThePairStillCorresponds) {
  // Image1 is image0 shifted by (+4, -3) network px. Feature A (channel 0) is at (10, 8) in image0
  // and (14, 5) in image1; feature B (channel 1) at (8, 10) and (12, 7). The match pairs image0's
  // A at (10, 8) with image1's B at (12, 7): one way, image1's point moves to A at (14, 5); the
  // other, image0's point moves to B at (8, 10). Both ways, each moves half: (9, 9) and (13, 6),
  // which differ by the shift, as the two one-way pairs do.
  Features f0, f1;
  for (Features* f : {&f0, &f1}) f->dense_scale = cv::Point2d(0.5, 0.5), f->fine_size = cv::Size(30, 20);
  f0.fine = cv::Mat::zeros(2, 30 * 20, CV_32F), f1.fine = cv::Mat::zeros(2, 30 * 20, CV_32F);
  f0.fine.at<float>(0, 8 * 30 + 10) = 30, f0.fine.at<float>(1, 10 * 30 + 8) = 30;
  f1.fine.at<float>(0, 5 * 30 + 14) = 30, f1.fine.at<float>(1, 7 * 30 + 12) = 30;
  auto image = [](double x, double y) { return cv::Point2f(static_cast<float>(2 * x + 0.5), static_cast<float>(2 * y + 0.5)); };
  std::vector<cv::Point2f> points0 = {image(10, 8)}, points1 = {image(12, 7)};
  ASSERT_TRUE(RefineMatchesFineBothWays(f0, f1, &points0, &points1));
  EXPECT_NEAR(points0[0].x, image(9, 9).x, 1e-3);
  EXPECT_NEAR(points0[0].y, image(9, 9).y, 1e-3);
  EXPECT_NEAR(points1[0].x, image(13, 6).x, 1e-3);
  EXPECT_NEAR(points1[0].y, image(13, 6).y, 1e-3);
  // Without fine maps neither point moves.
  Features plain1 = f1;
  plain1.fine.release();
  points0 = {image(10, 8)}, points1 = {image(12, 7)};
  EXPECT_FALSE(RefineMatchesFineBothWays(f0, plain1, &points0, &points1));
  EXPECT_EQ(points0[0], image(10, 8));
  EXPECT_EQ(points1[0], image(12, 7));
}

}  // namespace
}  // namespace mapglue
