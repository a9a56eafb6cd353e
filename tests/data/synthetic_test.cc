#include "mapglue/data/synthetic.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"

namespace mapglue {
namespace {

bool Near(const cv::Vec3b& p, int r, int g, int b, int tol) {
  return std::abs(p[0] - r) <= tol && std::abs(p[1] - g) <= tol && std::abs(p[2] - b) <= tol;
}

// Classes read back from the map's flat colours.
enum Class { kOther, kRoad, kBuilding, kWater, kVegetation };

Class Classify(const cv::Vec3b& p) {
  if (Near(p, 255, 255, 255, 4) || Near(p, 252, 214, 164, 4)) return kRoad;
  if (Near(p, 217, 208, 201, 4)) return kBuilding;
  if (Near(p, 170, 211, 223, 4)) return kWater;
  if (p[1] > p[0] + 15 && p[1] > p[2] + 15) return kVegetation;
  return kOther;
}

cv::Mat ClassMask(const cv::Mat& map, Class c) {
  cv::Mat mask(map.size(), CV_8U);
  for (int y = 0; y < map.rows; ++y)
    for (int x = 0; x < map.cols; ++x)
      mask.at<uchar>(y, x) = Classify(map.at<cv::Vec3b>(y, x)) == c ? 255 : 0;
  return mask;
}

cv::Mat Gray(const cv::Mat& rgb) {
  cv::Mat g;
  cv::cvtColor(rgb, g, cv::COLOR_RGB2GRAY);
  g.convertTo(g, CV_32F);
  return g;
}

cv::Mat GradientMagnitude(const cv::Mat& rgb) {
  cv::Mat gx, gy, mag;
  const cv::Mat g = Gray(rgb);
  cv::Sobel(g, gx, CV_32F, 1, 0);
  cv::Sobel(g, gy, CV_32F, 0, 1);
  cv::magnitude(gx, gy, mag);
  return mag;
}

// Normalised cross-correlation of a's interior with b's interior shifted by (dx, dy).
double Ncc(const cv::Mat& a, const cv::Mat& b, int dx, int dy) {
  const int m = 16;
  const cv::Rect ra(m, m, a.cols - 2 * m, a.rows - 2 * m), rb = ra + cv::Point(dx, dy);
  cv::Mat r;
  cv::matchTemplate(a(ra), b(rb), r, cv::TM_CCOEFF_NORMED);
  return r.at<float>(0, 0);
}

cv::Mat LocalStd(const cv::Mat& gray) {
  cv::Mat mean, sq;
  cv::blur(gray, mean, {7, 7});
  cv::blur(gray.mul(gray), sq, {7, 7});
  cv::Mat var = sq - mean.mul(mean), out;
  cv::max(var, 0, var);
  cv::sqrt(var, out);
  return out;
}

TEST(Synthetic, SameSeedSamePixels) {
  const SyntheticScene a = GenerateScene({{320, 240}, 7}), b = GenerateScene({{320, 240}, 7});
  EXPECT_EQ(cv::norm(a.map, b.map, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(a.aerial, b.aerial, cv::NORM_INF), 0);
  const SyntheticScene c = GenerateScene({{320, 240}, 8});
  cv::Mat diff;
  cv::absdiff(a.map, c.map, diff);
  EXPECT_GT(cv::countNonZero(diff.reshape(1)), static_cast<int>(diff.total()) / 10);
  cv::absdiff(a.aerial, c.aerial, diff);
  EXPECT_GT(cv::countNonZero(diff.reshape(1)), static_cast<int>(diff.total()) / 2);
}

TEST(Synthetic, SizesAndTypes) {
  for (const cv::Size size : {cv::Size(64, 64), cv::Size(300, 200), cv::Size(200, 520)}) {
    const SyntheticScene s = GenerateScene({size, 3});
    EXPECT_EQ(s.map.size(), size);
    EXPECT_EQ(s.aerial.size(), size);
    EXPECT_EQ(s.map.type(), CV_8UC3);
    EXPECT_EQ(s.aerial.type(), CV_8UC3);
  }
}

TEST(Synthetic, RejectsBadSizes) {
  EXPECT_THROW(GenerateScene({{63, 100}, 1}), Error);
  EXPECT_THROW(GenerateScene({{100, 8193}, 1}), Error);
  EXPECT_THROW((SceneOptions{{0, 0}, 1}.Check()), Error);
  EXPECT_NO_THROW((SceneOptions{{64, 8192}, 1}.Check()));
}

TEST(Synthetic, MapRoadsAreDarkAsphaltInAerial) {
  const SyntheticScene s = GenerateScene({{640, 480}, 11});
  cv::Mat roads = ClassMask(s.map, kRoad);
  cv::erode(roads, roads, cv::Mat());
  int dark = 0, total = 0;
  for (int y = 0; y < roads.rows; ++y) {
    for (int x = 0; x < roads.cols; ++x) {
      if (!roads.at<uchar>(y, x)) continue;
      const cv::Vec3b p = s.aerial.at<cv::Vec3b>(y, x);
      const int hi = std::max({p[0], p[1], p[2]}), lo = std::min({p[0], p[1], p[2]});
      ++total;
      dark += (p[0] + p[1] + p[2]) / 3 < 130 && hi - lo < 40;
    }
  }
  ASSERT_GT(total, 1000);
  EXPECT_GT(static_cast<double>(dark) / total, 0.85);
}

TEST(Synthetic, MapAndAerialAreAligned) {
  for (const uint64_t seed : {1, 2, 3}) {
    const SyntheticScene s = GenerateScene({{480, 360}, seed});
    const cv::Mat a = GradientMagnitude(s.map), b = GradientMagnitude(s.aerial);
    const double zero = Ncc(a, b, 0, 0);
    const double shifted = std::max({Ncc(a, b, 5, 0), Ncc(a, b, 0, 5), Ncc(a, b, -5, -5)});
    // Texture makes the aerial gradients noisy, but the shared edges must line up only at zero shift.
    EXPECT_GT(zero, shifted + 0.1) << "seed " << seed << ": " << zero << " vs " << shifted;
    EXPECT_GT(zero, 1.8 * shifted) << "seed " << seed << ": " << zero << " vs " << shifted;
  }
}

TEST(Synthetic, AerialIsTextured) {
  const SyntheticScene s = GenerateScene({{640, 480}, 5});
  const cv::Mat map_std = LocalStd(Gray(s.map)), aerial_std = LocalStd(Gray(s.aerial));
  cv::Mat flat = map_std < 0.5;
  ASSERT_GT(cv::countNonZero(flat), static_cast<int>(flat.total()) / 4);
  const double map_mean = cv::mean(map_std, flat)[0], aerial_mean = cv::mean(aerial_std, flat)[0];
  EXPECT_GT(aerial_mean, 4.0);
  EXPECT_GT(aerial_mean, 10 * map_mean + 2);
}

TEST(Synthetic, ClassProportionsAreSane) {
  int with_water = 0, with_vegetation = 0;
  const int seeds = 8;
  for (uint64_t seed = 1; seed <= seeds; ++seed) {
    const SyntheticScene s = GenerateScene({{640, 480}, seed});
    const double n = static_cast<double>(s.map.total());
    const double roads = cv::countNonZero(ClassMask(s.map, kRoad)) / n;
    const double buildings = cv::countNonZero(ClassMask(s.map, kBuilding)) / n;
    EXPECT_GT(roads, 0.05) << "seed " << seed;
    EXPECT_LT(roads, 0.30) << "seed " << seed;
    EXPECT_GT(buildings, 0.05) << "seed " << seed;
    with_water += cv::countNonZero(ClassMask(s.map, kWater)) / n > 0.005;
    with_vegetation += cv::countNonZero(ClassMask(s.map, kVegetation)) / n > 0.01;
  }
  EXPECT_GE(with_water, seeds - 2);
  EXPECT_GE(with_vegetation, seeds - 2);
}

}  // namespace
}  // namespace mapglue
