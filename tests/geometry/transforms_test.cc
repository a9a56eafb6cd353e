#include "mapglue/geometry/transforms.h"

#include <gtest/gtest.h>

#include <cmath>

#include "mapglue/core/error.h"

namespace mapglue {
namespace {

// Recovers rotation and scale from the linear part of a similarity.
void Decompose(const Homography& h, double* rotation_deg, double* scale) {
  *scale = std::hypot(h(0, 0), h(1, 0));
  *rotation_deg = std::atan2(h(1, 0), h(0, 0)) * 180.0 / CV_PI;
}

TEST(Transforms, PaperRanges) {
  const auto easy = RangesFor(Difficulty::kEasy), normal = RangesFor(Difficulty::kNormal),
             hard = RangesFor(Difficulty::kHard);
  EXPECT_EQ(easy.max_rotation_deg, 36);
  EXPECT_EQ(normal.max_rotation_deg, 72);
  EXPECT_EQ(hard.max_rotation_deg, 180);
  EXPECT_DOUBLE_EQ(easy.min_scale, 0.9);
  EXPECT_DOUBLE_EQ(normal.max_scale, 1.2);
  EXPECT_DOUBLE_EQ(hard.min_scale, 0.7);
  EXPECT_DOUBLE_EQ(easy.max_translation, 0.1);
  EXPECT_DOUBLE_EQ(normal.max_translation, 0.2);
  EXPECT_DOUBLE_EQ(hard.max_translation, 0.3);
}

TEST(Transforms, SamplesStayInRangeAndCoverIt) {
  const cv::Size size(640, 480);
  for (Difficulty d : {Difficulty::kEasy, Difficulty::kNormal, Difficulty::kHard}) {
    const auto ranges = RangesFor(d);
    std::mt19937_64 rng(7);
    double max_rot = 0, min_s = 10, max_s = 0, max_tx = 0;
    for (int i = 0; i < 2000; ++i) {
      const auto t = SampleTransform(ranges, size, rng);
      double rot, scale;
      Decompose(t.H, &rot, &scale);
      EXPECT_NEAR(rot, t.rotation_deg, 1e-9);
      EXPECT_NEAR(scale, t.scale, 1e-12);
      EXPECT_LE(std::abs(t.rotation_deg), ranges.max_rotation_deg);
      EXPECT_LE(std::abs(t.tx), ranges.max_translation * size.width);
      EXPECT_LE(std::abs(t.ty), ranges.max_translation * size.height);
      max_rot = std::max(max_rot, std::abs(t.rotation_deg));
      min_s = std::min(min_s, t.scale), max_s = std::max(max_s, t.scale);
      max_tx = std::max(max_tx, std::abs(t.tx) / size.width);
      // The centre moves exactly by the translation: rotation and scale are about the centre.
      const cv::Point2d c(319.5, 239.5), m = Project(t.H, c);
      EXPECT_NEAR(m.x - c.x, t.tx, 1e-9);
      EXPECT_NEAR(m.y - c.y, t.ty, 1e-9);
    }
    EXPECT_GT(max_rot, 0.97 * ranges.max_rotation_deg) << DifficultyName(d);
    EXPECT_LT(min_s, ranges.min_scale + 0.01);
    EXPECT_GT(max_s, ranges.max_scale - 0.01);
    EXPECT_GT(max_tx, 0.97 * ranges.max_translation);
  }
}

TEST(Transforms, SameSeedSameTransform) {
  std::mt19937_64 a(42), b(42), c(43);
  const auto ta = SampleTransform(RangesFor(Difficulty::kHard), {400, 400}, a);
  const auto tb = SampleTransform(RangesFor(Difficulty::kHard), {400, 400}, b);
  const auto tc = SampleTransform(RangesFor(Difficulty::kHard), {400, 400}, c);
  for (int i = 0; i < 9; ++i) EXPECT_EQ(ta.H.val[i], tb.H.val[i]);
  EXPECT_NE(ta.rotation_deg, tc.rotation_deg);
}

TEST(Transforms, CellSeedsAreDistinctAndStable) {
  const uint64_t s = CellSeed(0, "Optical-Map/pair1", Difficulty::kEasy, 0);
  EXPECT_EQ(s, CellSeed(0, "Optical-Map/pair1", Difficulty::kEasy, 0));
  EXPECT_NE(s, CellSeed(0, "Optical-Map/pair1", Difficulty::kEasy, 1));
  EXPECT_NE(s, CellSeed(0, "Optical-Map/pair1", Difficulty::kNormal, 0));
  EXPECT_NE(s, CellSeed(0, "Optical-Map/pair2", Difficulty::kEasy, 0));
  EXPECT_NE(s, CellSeed(1, "Optical-Map/pair1", Difficulty::kEasy, 0));
}

TEST(Transforms, ParseDifficulty) {
  EXPECT_EQ(ParseDifficulty("Hard"), Difficulty::kHard);
  EXPECT_THROW(ParseDifficulty("extreme"), Error);
  TransformRanges bad;
  bad.min_scale = 0;
  EXPECT_THROW(bad.Check(), Error);
}

}  // namespace
}  // namespace mapglue
