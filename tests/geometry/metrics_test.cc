#include "mapglue/geometry/metrics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "mapglue/core/error.h"

namespace mapglue {
namespace {

const double kInf = std::numeric_limits<double>::infinity();

TEST(Metrics, AucTestVectorOfTheDesign) {
  const auto auc = PoseAuc({0.5, 2, kInf, 4}, {1, 3, 5});
  ASSERT_EQ(auc.size(), 3u);
  EXPECT_NEAR(auc[0], 0.1875, 1e-12);
  EXPECT_NEAR(auc[1], 0.375, 1e-12);
  EXPECT_NEAR(auc[2], 0.525, 1e-12);
}

TEST(Metrics, AucEdgeCases) {
  EXPECT_NEAR(PoseAuc({0, 0}, {3})[0], 1.0, 1e-12);
  EXPECT_NEAR(PoseAuc({kInf, kInf}, {3})[0], 0.0, 1e-12);
  EXPECT_NEAR(PoseAuc({}, {3})[0], 0.0, 1e-12);
  EXPECT_NEAR(PoseAuc({3}, {3})[0], 0.0, 1e-12);  // an error equal to the threshold does not count
}

TEST(Metrics, MatchNfaIsTheBinomialTail) {
  const cv::Size size(100, 100);
  const double p = CV_PI * 4 / 1e4;  // 2 px in 100 x 100
  // All of n agree: P = p^n.
  EXPECT_NEAR(Log10MatchNfa(6, 6, 2, size), 6 * std::log10(p), 1e-9);
  // k = n - 1: n p^(n-1) (1 - p) + p^n.
  EXPECT_NEAR(Log10MatchNfa(6, 5, 2, size), std::log10(6 * std::pow(p, 5) * (1 - p) + std::pow(p, 6)), 1e-9);
  // The number of tests multiplies; nothing agreeing is certain.
  EXPECT_NEAR(Log10MatchNfa(6, 6, 2, size, 100), 2 + 6 * std::log10(p), 1e-9);
  EXPECT_EQ(Log10MatchNfa(50, 0, 2, size), 0);
  // About n p agreeing is what chance gives: NFA near 1. 20 of 40 is far stronger than 40 of 2,000
  // (the same inlier count in a larger, noisier match set), which is what lets it rank an ensemble.
  EXPECT_GT(Log10MatchNfa(2000, 3, 2, size), -0.5);
  EXPECT_LT(Log10MatchNfa(40, 20, 2, size), Log10MatchNfa(2000, 40, 2, size));
  EXPECT_LT(Log10MatchNfa(2000, 40, 2, size), -10);
  EXPECT_THROW(Log10MatchNfa(5, 6, 2, size), Error);
}

TEST(Metrics, MeanCornerError) {
  const cv::Size size(101, 51);
  EXPECT_NEAR(MeanCornerError(Translation(3, 4), Homography::eye(), size), 5.0, 1e-12);
  // Scaling by 2 about the origin moves the corners (0,0), (100,0), (100,50), (0,50) by 0, 100, |(100,50)|, 50.
  const double expected = (0 + 100 + std::hypot(100, 50) + 50) / 4;
  EXPECT_NEAR(MeanCornerError(ResizeTransform(2, 2) * Translation(-0.5, -0.5) * ResizeTransform(1, 1),
                              Translation(-0.5, -0.5), size),
              expected, 1e-9);
  EXPECT_EQ(MeanCornerError(Homography::zeros(), Homography::eye(), size), kInf);
  // A corner sent to infinity.
  const Homography at_infinity{1, 0, 0, 0, 1, 0, -0.01, 0, 1};
  EXPECT_EQ(MeanCornerError(at_infinity, Homography::eye(), size), kInf);
}

TEST(Metrics, ReprojectionErrorsAndCounts) {
  const auto errors = ReprojectionErrors(Translation(1, 0), {{0, 0}, {5, 5}, {2, 2}}, {{1, 0}, {6, 9}, {3, 5}});
  ASSERT_EQ(errors.size(), 3u);
  EXPECT_NEAR(errors[0], 0, 1e-12);
  EXPECT_NEAR(errors[1], 4, 1e-12);
  EXPECT_NEAR(errors[2], 3, 1e-12);
  EXPECT_EQ(CountBelow(errors, 3), 1);
  EXPECT_EQ(CountBelow(errors, 3.5), 2);
}

}  // namespace
}  // namespace mapglue
