#include "mapglue/geometry/estimator.h"

#include <gtest/gtest.h>

#include <random>

#include "mapglue/core/error.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/geometry/transforms.h"

namespace mapglue {
namespace {

struct Scene {
  std::vector<cv::Point2f> p0, p1;
  std::vector<bool> is_inlier;
};

// `n` matches under `h`, with Gaussian noise `sigma` on inliers and a fraction of uniform outliers.
Scene MakeScene(const Homography& h, int n, double outlier_fraction, double sigma, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(0, 640), uy(0, 480);
  std::normal_distribution<double> noise(0, sigma);
  Scene s;
  for (int i = 0; i < n; ++i) {
    const cv::Point2d a(ux(rng), uy(rng));
    const bool inlier = i >= outlier_fraction * n;
    cv::Point2d b = inlier ? Project(h, a) + cv::Point2d(noise(rng), noise(rng)) : cv::Point2d(ux(rng), uy(rng));
    s.p0.emplace_back(a);
    s.p1.emplace_back(b);
    s.is_inlier.push_back(inlier);
  }
  return s;
}

TEST(Estimator, RecoversHomographyWithOutliers) {
  const Homography truth =
      SimilarityAboutCentre({640, 480}, 30, 1.1, 20, -15) * Homography{1, 0.02, 0, 0.01, 1, 0, 1e-5, -2e-5, 1};
  const Scene s = MakeScene(truth, 500, 0.6, 0.5, 1);
  const HomographyResult r = EstimateHomography(s.p0, s.p1);
  ASSERT_TRUE(r.success) << r.failure;
  EXPECT_LT(MeanCornerError(r.H, truth, {640, 480}), 1.0);
  int agree = 0;
  for (size_t i = 0; i < s.p0.size(); ++i) agree += r.inliers[i] == s.is_inlier[i];
  EXPECT_GT(agree, 0.95 * s.p0.size());
  EXPECT_EQ(r.num_matches, 500);
  EXPECT_NEAR(r.num_inliers, 200, 15);
}

TEST(Estimator, ProsacUsesTheScoresAndKeepsTheCallersOrder) {
  const Homography truth = SimilarityAboutCentre({640, 480}, -20, 1.05, -10, 12);
  // 85 % outliers: the inliers (the last 15 %) get the high scores.
  const Scene s = MakeScene(truth, 400, 0.85, 0.5, 3);
  std::vector<float> scores;
  for (bool inlier : s.is_inlier) scores.push_back(inlier ? 0.9f : 0.1f);
  RansacOptions o;
  o.sampler = "prosac";
  const HomographyResult r = EstimateHomography(s.p0, s.p1, o, scores);
  ASSERT_TRUE(r.success) << r.failure;
  EXPECT_LT(MeanCornerError(r.H, truth, {640, 480}), 1.0);
  int agree = 0;
  for (size_t i = 0; i < s.p0.size(); ++i) agree += r.inliers[i] == s.is_inlier[i];
  EXPECT_GT(agree, 0.95 * s.p0.size());  // the flags are in the caller's order, not the sorted one
  EXPECT_GT(r.residual_px, 0.3);          // the inliers' noise is 0.5 px per axis
  EXPECT_LT(r.residual_px, 1.2);
  EXPECT_THROW(EstimateHomography(s.p0, s.p1, o, {}), Error);  // prosac needs the scores
  o.sampler = "random";
  EXPECT_THROW(EstimateHomography(s.p0, s.p1, o), Error);
}

TEST(Estimator, InlierResidualIsTheRmsOverTheFlaggedMatches) {
  const Homography shift = Translation(1, 0);
  const std::vector<cv::Point2f> p0{{0, 0}, {10, 0}, {0, 10}}, p1{{1, 0}, {15, 3}, {2, 10}};
  // Errors 0, 5 and 1 px; the RMS of the first and last is sqrt(0.5).
  EXPECT_NEAR(InlierResidual(shift, p0, p1, {true, false, true}), std::sqrt(0.5), 1e-9);
  EXPECT_NEAR(InlierResidual(shift, p0, p1, {false, true, false}), 5, 1e-9);
  EXPECT_EQ(InlierResidual(shift, p0, p1, {false, false, false}), 0);
}

TEST(Estimator, Deterministic) {
  const Scene s = MakeScene(SimilarityAboutCentre({640, 480}, -50, 0.9, 5, 5), 300, 0.5, 1.0, 2);
  const auto a = EstimateHomography(s.p0, s.p1), b = EstimateHomography(s.p0, s.p1);
  ASSERT_TRUE(a.success);
  for (int i = 0; i < 9; ++i) EXPECT_EQ(a.H.val[i], b.H.val[i]);
  EXPECT_EQ(a.inliers, b.inliers);
}

TEST(Estimator, TooFewOrDegenerateMatchesFailCleanly) {
  const std::vector<cv::Point2f> three{{0, 0}, {1, 0}, {0, 1}};
  auto r = EstimateHomography(three, three);
  EXPECT_FALSE(r.success);
  EXPECT_EQ(r.inliers.size(), 3u);
  EXPECT_NE(r.failure.find("fewer than 4"), std::string::npos);

  // All points on one line, and all points identical: no valid model.
  std::vector<cv::Point2f> line, same;
  for (int i = 0; i < 50; ++i) line.emplace_back(i, 2 * i), same.emplace_back(5, 5);
  r = EstimateHomography(line, line);
  EXPECT_FALSE(r.success);
  EXPECT_TRUE(IsFinite(r.H));
  r = EstimateHomography(same, same);
  EXPECT_FALSE(r.success);

  std::vector<cv::Point2f> with_nan(10, {1, 1});
  with_nan[3].x = std::nanf("");
  EXPECT_FALSE(EstimateHomography(with_nan, with_nan).success);
  EXPECT_THROW(EstimateHomography(three, line), Error);
}

TEST(Estimator, OptionsAreChecked) {
  RansacOptions o;
  o.confidence = 1.0;
  EXPECT_THROW(o.Check(), Error);
  o = {};
  o.threshold = 0;
  EXPECT_THROW(o.Check(), Error);
  o = {};
  o.refit_scale = -1;
  EXPECT_THROW(o.Check(), Error);
}

// Matches between keypoints on an 8 px lattice in both images (the shipped detector's): every
// correct match is up to 4 px off per axis. MAGSAC++ at 1.5 px fits the few that happen to land
// close; the refit averages all of them and lands closer to the truth (mean over eight scenes).
TEST(Estimator, RefitAveragesLatticeNoiseThatTheConsensusFitsToASubset) {
  const Homography truth = SimilarityAboutCentre({640, 480}, 17, 0.95, 12, -7);
  const cv::Size size(640, 480);
  auto snap = [](double v) { return std::floor(v / 8) * 8 + 4; };
  double before = 0, after = 0;
  for (int seed = 1; seed <= 8; ++seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> ux(0, 640), uy(0, 480);
    std::vector<cv::Point2f> p0, p1;
    for (int i = 0; i < 600; ++i) {
      const cv::Point2d a(snap(ux(rng)), snap(uy(rng)));
      const cv::Point2d b = i < 200 ? cv::Point2d(ux(rng), uy(rng)) : Project(truth, a);  // a third outliers
      p0.emplace_back(a);
      p1.emplace_back(static_cast<float>(snap(b.x)), static_cast<float>(snap(b.y)));
    }
    RansacOptions plain;
    plain.seed = seed;
    const HomographyResult consensus = EstimateHomography(p0, p1, plain);
    ASSERT_TRUE(consensus.success);
    RansacOptions refit = plain;
    refit.refit_scale = 8;
    const HomographyResult refined = EstimateHomography(p0, p1, refit);
    ASSERT_TRUE(refined.success);
    EXPECT_EQ(static_cast<int>(refined.inliers.size()), 600);
    before += MeanCornerError(consensus.H, truth, size) / 8;
    after += MeanCornerError(refined.H, truth, size) / 8;
  }
  EXPECT_LT(after, 0.8);
  EXPECT_LT(after, 0.75 * before) << "consensus " << before << " px";
}

// The affine model: an affine truth with outliers is recovered with a 6-parameter model (last row
// exactly 0 0 1). With lattice-noisy matches that cover only part of the image (as real
// cross-modal matches do: where the map has content) it lands far closer to the truth at the
// corners than the 8-parameter homography, whose two extra parameters fit the noise and
// extrapolate it (mean over eight scenes).
TEST(Estimator, AffineModelFitsAffineTruthAndResistsLatticeNoise) {
  const cv::Size size(640, 480);
  const Homography truth = SimilarityAboutCentre(size, -33, 1.08, -20, 14) * Homography{1, 0.03, 0, 0.01, 1, 0, 0, 0, 1};
  RansacOptions affine;
  affine.model = "affine";
  const Scene exact = MakeScene(truth, 400, 0.5, 0.3, 7);
  const HomographyResult r = EstimateHomography(exact.p0, exact.p1, affine);
  ASSERT_TRUE(r.success) << r.failure;
  EXPECT_EQ(r.H(2, 0), 0.0);
  EXPECT_EQ(r.H(2, 1), 0.0);
  EXPECT_LT(MeanCornerError(r.H, truth, size), 0.3);
  for (size_t i = 0; i < exact.p0.size(); ++i) {
    if (r.inliers[i]) {
      EXPECT_TRUE(exact.is_inlier[i]) << i;
    }
  }

  auto snap = [](double v) { return std::floor(v / 8) * 8 + 4; };
  double homography_error = 0, affine_error = 0;
  for (int seed = 1; seed <= 8; ++seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> ux(0, 640), uy(0, 480), part_x(120, 360), part_y(140, 340);
    std::vector<cv::Point2f> p0, p1;
    for (int i = 0; i < 600; ++i) {
      const bool outlier = i < 200;
      const cv::Point2d a(snap(outlier ? ux(rng) : part_x(rng)), snap(outlier ? uy(rng) : part_y(rng)));
      const cv::Point2d b = outlier ? cv::Point2d(ux(rng), uy(rng)) : Project(truth, a);
      p0.emplace_back(a);
      p1.emplace_back(static_cast<float>(snap(b.x)), static_cast<float>(snap(b.y)));
    }
    RansacOptions h, a = affine;
    h.threshold = a.threshold = 5;
    h.seed = a.seed = seed;
    const HomographyResult rh = EstimateHomography(p0, p1, h), ra = EstimateHomography(p0, p1, a);
    ASSERT_TRUE(rh.success && ra.success);
    homography_error += MeanCornerError(rh.H, truth, size) / 8;
    affine_error += MeanCornerError(ra.H, truth, size) / 8;
  }
  EXPECT_LT(affine_error, 0.5 * homography_error) << "homography " << homography_error << " affine " << affine_error;
  RansacOptions bad;
  bad.model = "similarity";
  EXPECT_THROW(bad.Check(), Error);
}

// With exact matches the refit converges to the truth from a start 2 px off.
TEST(Estimator, RefitConvergesToExactMatches) {
  const Homography truth = SimilarityAboutCentre({640, 480}, -25, 1.1, -5, 9);
  const cv::Size size(640, 480);
  const Scene s = MakeScene(truth, 300, 0.0, 0.0, 4);
  const Homography start = truth * SimilarityAboutCentre(size, 0.3, 1.0, 2, -1);
  ASSERT_GT(MeanCornerError(start, truth, size), 1.0);
  EXPECT_LT(MeanCornerError(RefitHomography(start, s.p0, s.p1, 8), truth, size), 1e-3);
  EXPECT_THROW(RefitHomography(start, s.p0, s.p1, 0), Error);
}

}  // namespace
}  // namespace mapglue
