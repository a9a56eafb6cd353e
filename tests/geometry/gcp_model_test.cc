#include "mapglue/geometry/gcp_model.h"

#include <gtest/gtest.h>

#include <random>

#include "mapglue/core/error.h"

namespace mapglue {
namespace {

// A known smooth distortion of order 2 or 3 (pixels of a 2000 x 1500 image -> about the same).
cv::Point2d Truth(const cv::Point2d& p, int order) {
  const double u = p.x / 1000 - 1, v = p.y / 1000 - 0.75;
  cv::Point2d q(100 + 0.98 * p.x + 0.05 * p.y + 12 * u * u - 7 * u * v + 5 * v * v,
                -40 - 0.04 * p.x + 1.01 * p.y + 6 * u * u + 9 * u * v - 11 * v * v);
  if (order == 3) q += cv::Point2d(4 * u * u * u - 3 * u * v * v, 2 * v * v * v + 5 * u * u * v);
  return q;
}

struct Cloud {
  std::vector<cv::Point2d> src, ref;
  std::vector<bool> outlier;
};

Cloud MakeCloud(int n, double outlier_fraction, int order, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> x(0, 2000), y(0, 1500), u(0, 1), off(-200, 200);
  Cloud c;
  for (int i = 0; i < n; ++i) {
    const cv::Point2d p(x(rng), y(rng));
    cv::Point2d q = Truth(p, order);
    const bool bad = u(rng) < outlier_fraction;
    if (bad) q += cv::Point2d(off(rng), off(rng)) + cv::Point2d(30, 30);
    c.src.push_back(p);
    c.ref.push_back(q);
    c.outlier.push_back(bad);
  }
  return c;
}

TEST(GcpModel, PolynomialsRecoverAKnownDistortionDespiteOutliers) {
  for (int order : {2, 3}) {
    const Cloud c = MakeCloud(300, 0.25, order, 7 + order);
    GcpFitOptions o;
    o.transform = order == 2 ? "poly2" : "poly3";
    o.threshold_px = 1;
    const GcpFitResult r = FitGcpModel(c.src, c.ref, o);
    ASSERT_TRUE(r.success) << r.failure;
    EXPECT_EQ(r.model.order, order);
    EXPECT_LT(r.rms_px, 1e-6);
    for (size_t i = 0; i < c.src.size(); ++i) EXPECT_EQ(bool(r.inliers[i]), !c.outlier[i]) << i;
    // Exact away from the control points, and the inverse undoes the forward model.
    for (const cv::Point2d p : {cv::Point2d(10, 10), cv::Point2d(1990, 20), cv::Point2d(1000, 750)}) {
      EXPECT_LT(cv::norm(r.model.Forward(p) - Truth(p, order)), 1e-6) << o.transform;
      EXPECT_LT(cv::norm(r.model.Inverse(r.model.Forward(p)) - p), 1e-6) << o.transform;
    }
  }
}

TEST(GcpModel, OrderTwoCannotFitOrderThreeAndAffineCannotFitOrderTwo) {
  // The lower orders leave residuals of the size of the missing terms: a fit is not a tautology.
  const Cloud three = MakeCloud(200, 0, 3, 3), two = MakeCloud(200, 0, 2, 4);
  GcpFitOptions o;
  o.threshold_px = 100;
  o.transform = "poly2";
  EXPECT_GT(FitGcpModel(three.src, three.ref, o).rms_px, 0.3);
  o.transform = "affine";
  EXPECT_GT(FitGcpModel(two.src, two.ref, o).rms_px, 1.0);
}

TEST(GcpModel, HomographyAndAffineAreExactAndGiveTheirMatrix) {
  const Homography h(0.9, -0.2, 30, 0.25, 1.1, -12, 1e-5, -2e-5, 1);
  const Homography a(0.9, -0.2, 30, 0.25, 1.1, -12, 0, 0, 1);
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> x(0, 1000);
  for (const auto& [name, m] : {std::make_pair(std::string("homography"), h), std::make_pair(std::string("affine"), a)}) {
    std::vector<cv::Point2d> s, d;
    for (int i = 0; i < 50; ++i) {
      s.emplace_back(x(rng), x(rng));
      d.push_back(Project(m, s.back()));
    }
    s.emplace_back(500, 500);
    d.emplace_back(0, 0);  // one outlier
    GcpFitOptions o;
    o.transform = name;
    const GcpFitResult r = FitGcpModel(s, d, o);
    ASSERT_TRUE(r.success) << name << ": " << r.failure;
    EXPECT_EQ(r.num_inliers, 50) << name;
    EXPECT_FALSE(r.inliers.back()) << name;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) EXPECT_NEAR(r.model.H(i, j), m(i, j), 1e-5 * (1 + std::abs(m(i, j)))) << name;
    EXPECT_LT(cv::norm(r.model.Inverse(cv::Point2d(100, 200)) - Project(Invert(m), cv::Point2d(100, 200))), 1e-4);
    EXPECT_EQ(GcpModelJson(r.model)["transform"], name);
  }
}

TEST(GcpModel, TooFewOrDegeneratePointsAreFailuresNotExceptions) {
  GcpFitOptions o;
  o.transform = "poly3";
  std::vector<cv::Point2d> s = {{0, 0}, {1, 0}, {0, 1}, {1, 1}, {2, 2}}, d = s;
  GcpFitResult r = FitGcpModel(s, d, o);
  EXPECT_FALSE(r.success);
  EXPECT_NE(r.failure.find("at least 11"), std::string::npos) << r.failure;
  // Collinear points do not determine an affine map.
  o.transform = "affine";
  s.clear();
  for (int i = 0; i < 10; ++i) s.emplace_back(i, 2 * i);
  r = FitGcpModel(s, s, o);
  EXPECT_FALSE(r.success);
  o.transform = "spline";
  EXPECT_THROW(FitGcpModel(s, s, o), Error);
}

}  // namespace
}  // namespace mapglue
