#include "mapglue/geometry/metrics.h"

#include <gtest/gtest.h>

#include <limits>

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
