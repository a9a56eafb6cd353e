#include "mapglue/geometry/homography.h"

#include <gtest/gtest.h>

namespace mapglue {
namespace {

TEST(Homography, ResizeTransformMatchesPixelCentres) {
  // Halving: pixel centres 0 and 1 of the big image average into centre 0 of the small one.
  const Homography s = ResizeTransform(0.5, 0.5);
  EXPECT_NEAR(Project(s, {0.5, 0.5}).x, 0.0, 1e-12);
  EXPECT_NEAR(Project(s, {-0.5, -0.5}).y, -0.5, 1e-12);  // image edge stays the edge
  const Homography t = ResizeTransform(cv::Size(400, 300), cv::Size(200, 150));
  EXPECT_NEAR(Project(t, {399.5, 299.5}).x, 199.5, 1e-12);
}

TEST(Homography, InvertComposeRescale) {
  const Homography h{1.1, 0.1, 5, -0.05, 0.9, -3, 1e-4, 2e-4, 1};
  const Homography id = Normalize(Compose(Invert(h), h));
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(id.val[i], Homography::eye().val[i], 1e-12);
  const Homography s0 = ResizeTransform(0.5, 0.5), s1 = ResizeTransform(2, 3);
  const Homography hr = Rescale(h, s0, s1);
  const cv::Point2d p{37, 81};
  const cv::Point2d a = Project(hr, Project(s0, p)), b = Project(s1, Project(h, p));
  EXPECT_NEAR(a.x, b.x, 1e-9);
  EXPECT_NEAR(a.y, b.y, 1e-9);
}

TEST(Homography, OneBasedToZeroBased) {
  // A 1-based translation by (3, 4) is also a 0-based translation by (3, 4); a 1-based scale by 2
  // maps 0-based x to 2x + 1.
  const Homography s = FromOneBased({2, 0, 0, 0, 2, 0, 0, 0, 1});
  EXPECT_NEAR(Project(s, {0, 0}).x, 1.0, 1e-12);
  EXPECT_NEAR(Project(s, {10, 0}).x, 21.0, 1e-12);
}

TEST(Homography, DegenerateIsNotFinite) {
  EXPECT_FALSE(IsFinite(Homography::zeros()));
  Homography nan = Homography::eye();
  nan(0, 1) = std::nan("");
  EXPECT_FALSE(IsFinite(nan));
  EXPECT_TRUE(IsFinite(Homography::eye()));
}

}  // namespace
}  // namespace mapglue
