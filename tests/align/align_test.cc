// Tests of the dense structure alignment (align/): known answers on a synthetic map/aerial pair
// whose aerial image is warped by a known homography, refusals on pairs that do not match, option
// checks, and one real NIR-VIS-RS pair when the shared data is present.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <opencv2/imgproc.hpp>
#include <random>
#include <string>
#include <vector>

#include "mapglue/align/refine_homography.h"
#include "mapglue/align/structure.h"
#include "mapglue/core/error.h"
#include "mapglue/data/dataset.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/io/image.h"
#include "test_util.h"

namespace mapglue {
namespace {

// The structure optimum of the synthetic map/aerial pair is not its truth. The aerial rendering
// casts building shadows 2-4.5 px to the lower right (and tree shadows 1.5 px): extra edges
// parallel to the buildings' sides that the map does not have. Measured on the unwarped pair
// (identity truth), the NCC of the structure features over translations (a 1/8 px grid) peaks at
// (-0.375, -0.375) px for seeds 1-4, not at (0, 0); on the warped pairs below the refinement from
// the exact truth settles 1.12 (seed 1), 0.81 (seed 2) and 0.56 px (seed 3) mean corner error
// away, with a higher NCC than the truth's: the loss and the acceptance score both prefer that
// pose, and starts 0-5 px off all reach it. Same-modality pairs (the warped map against the map)
// have their optimum at the truth and stay within 0.1 px of it (measured 0.03-0.06 px). So the
// cross-modal known-answer bound is that offset plus a margin, not the 1 px / 0.1 px one would
// ask of an unbiased pair.
constexpr double kSyntheticOptimumPx = 1.4;

// The aerial image warped by T (rotation 20 deg, scale 1.05, a shift and a mild perspective);
// image0 = warped aerial, image1 = map, truth = T^-1 (warped-aerial pixels -> map pixels).
struct SyntheticPair {
  cv::Mat image0, image1, map;
  Homography truth;
  Homography T;
};

Homography TestTransform(const cv::Size& size) {
  return Normalize(PerspectiveAboutCentre(size, 4e-5, -3e-5) * SimilarityAboutCentre(size, 20, 1.05, 12, -8));
}

const SyntheticPair& Pair(uint64_t seed) {
  static std::map<uint64_t, SyntheticPair> cache;  // node-based: references stay valid
  const auto found = cache.find(seed);
  if (found != cache.end()) return found->second;
  SceneOptions o;
  o.seed = seed;
  const SyntheticScene scene = GenerateScene(o);
  SyntheticPair x;
  x.T = TestTransform(scene.map.size());
  x.truth = Invert(x.T);
  cv::warpPerspective(scene.aerial, x.image0, cv::Mat(x.T), scene.aerial.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  x.image1 = scene.map;
  x.map = scene.map;
  return cache.emplace(seed, x).first->second;
}

// H moved by displacing image0's four corners (in image1) by exactly `px` in random directions.
Homography Perturb(const Homography& h, const cv::Size& size, double px, uint64_t seed) {
  std::mt19937_64 rng(seed);
  return Normalize(test::PerturbCorners(h, size, px, rng));
}

bool SameMatrix(const Homography& a, const Homography& b) {
  for (int i = 0; i < 9; ++i)
    if (a.val[i] != b.val[i]) return false;
  return true;
}

TEST(AlignStructure, FeaturesAndCornerShift) {
  cv::Mat img(64, 64, CV_8UC3, cv::Scalar(200, 200, 200));
  cv::rectangle(img, cv::Rect(20, 0, 44, 64), cv::Scalar(20, 20, 20), -1);  // a vertical edge at x = 19.5
  const cv::Mat f = StructureFeatures(img, 0.7, 1.0);
  ASSERT_EQ(f.type(), CV_32FC2);
  ASSERT_EQ(f.size(), img.size());
  const cv::Vec2f at_edge = f.at<cv::Vec2f>(32, 20), flat = f.at<cv::Vec2f>(32, 45);
  EXPECT_GT(at_edge[0], 0.3f);  // vertical edge: gradient along x, doubled angle 0 -> (+, 0)
  EXPECT_NEAR(at_edge[1], 0.0f, 1e-4);
  EXPECT_NEAR(cv::norm(flat), 0.0, 1e-6);
  // Inverting the contrast gives the same features (the map/photo polarity gap).
  cv::Mat inverted = cv::Scalar::all(255) - img;
  EXPECT_LT(cv::norm(StructureFeatures(inverted, 0.7, 1.0), f, cv::NORM_INF), 1e-5);
  EXPECT_THROW(StructureFeatures(cv::Mat(), 0.7, 1.0), Error);
  EXPECT_THROW(StructureFeatures(cv::Mat(8, 8, CV_8UC4, cv::Scalar::all(1)), 0.7, 1.0), Error);

  const cv::Size size(100, 50);
  EXPECT_DOUBLE_EQ(CornerShift(Homography::eye(), Translation(3, 4), size), 5.0);
  EXPECT_DOUBLE_EQ(CornerShift(Translation(1, 1), Translation(1, 1), size), 0.0);
}

TEST(AlignRefine, ThreePixelsOffConvergeToTheStructureOptimum) {
  for (uint64_t seed : {1, 2, 3}) {
    const SyntheticPair& p = Pair(seed);
    const cv::Size size = p.image0.size();
    const RefineHomographyResult optimum = RefineHomography(p.image0, p.image1, p.truth);
    for (uint64_t r = 0; r < 2; ++r) {
      const Homography start = Perturb(p.truth, size, 3.0, 10 * seed + r);
      ASSERT_NEAR(MeanCornerError(start, p.truth, size), 3.0, 1e-3);
      const int64 t0 = cv::getTickCount();
      const RefineHomographyResult res = RefineHomography(p.image0, p.image1, start);
      const double ms = (cv::getTickCount() - t0) * 1000.0 / cv::getTickFrequency();
      const double err = MeanCornerError(res.H, p.truth, size);
      std::cout << "[refine] seed " << seed << ": 3.00 px -> " << err << " px, " << res.iterations << " iterations, "
                << res.num_samples << " samples, NCC " << res.score_before << " -> " << res.score_after << ", " << ms
                << " ms (640x480)\n";
      ASSERT_TRUE(res.accepted) << res.reason;
      EXPECT_TRUE(res.reason.empty());
      EXPECT_LT(err, kSyntheticOptimumPx);
      EXPECT_LT(MeanCornerError(res.H, optimum.H, size), 0.2);  // the same optimum as from the truth
      EXPECT_GT(res.score_after, res.score_before + 0.01);
      EXPECT_NEAR(res.update_px, CornerShift(start, res.H, size), 1e-9);
      EXPECT_GE(res.num_samples, RefineHomographyOptions().min_samples);
      EXPECT_LE(res.num_samples, RefineHomographyOptions().max_samples);
      EXPECT_GT(res.iterations, 0);
    }
  }
}

// The affine mode refines 6 parameters: from an affine start 3 px off, the result stays affine
// (last row exactly 0 0 1) and, on a same-modality pair (the map warped by an affine map against
// the map, optimum at the truth), converges to the truth.
TEST(AlignRefine, AffineModeKeepsTheModelAffine) {
  SceneOptions o;
  o.seed = 5;
  const cv::Mat map = GenerateScene(o).map;
  const cv::Size size = map.size();
  const Homography A = SimilarityAboutCentre(size, -12, 0.97, 6, 4) * Homography{1, 0.04, 0, -0.02, 1, 0, 0, 0, 1};
  cv::Mat image0;
  cv::warpPerspective(map, image0, cv::Mat(A), size, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  const Homography truth = Invert(A);
  const Homography start = truth * SimilarityAboutCentre(size, 0.4, 1.005, 1.5, -1.0);
  ASSERT_GT(MeanCornerError(start, truth, size), 2.0);
  RefineHomographyOptions affine;
  affine.affine = true;
  const RefineHomographyResult r = RefineHomography(image0, map, start, affine);
  ASSERT_TRUE(r.accepted) << r.reason;
  EXPECT_EQ(r.H(2, 0), 0.0);
  EXPECT_EQ(r.H(2, 1), 0.0);
  EXPECT_EQ(r.H(2, 2), 1.0);
  EXPECT_LT(MeanCornerError(r.H, truth, size), 0.1);
}

TEST(AlignRefine, TheTruthStaysPut) {
  // Same modality (the map warped against the map): the optimum is the truth.
  for (uint64_t seed : {1, 2, 3, 4}) {
    const SyntheticPair& p = Pair(seed);
    cv::Mat warped_map;
    cv::warpPerspective(p.map, warped_map, cv::Mat(p.T), p.map.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    const RefineHomographyResult res = RefineHomography(warped_map, p.map, p.truth);
    const double err = MeanCornerError(res.H, p.truth, p.map.size());
    std::cout << "[truth] map vs map, seed " << seed << ": " << err << " px (accepted " << res.accepted << ")\n";
    EXPECT_LT(err, 0.1);
    if (!res.accepted) {
      EXPECT_TRUE(SameMatrix(res.H, p.truth));
    }
  }
  // Map vs aerial: the truth moves to the structure optimum, at most kSyntheticOptimumPx away, and
  // only when the score agrees.
  for (uint64_t seed : {1, 2, 3}) {
    const SyntheticPair& p = Pair(seed);
    const RefineHomographyResult res = RefineHomography(p.image0, p.image1, p.truth);
    const double err = MeanCornerError(res.H, p.truth, p.image0.size());
    std::cout << "[truth] aerial vs map, seed " << seed << ": " << err << " px, NCC " << res.score_before << " -> "
              << res.score_after << "\n";
    EXPECT_LT(err, kSyntheticOptimumPx);
    if (res.accepted) {
      EXPECT_GE(res.score_after, res.score_before);
    }
  }
}

TEST(AlignRefine, StartsUpToFivePixelsApartAgree) {
  const SyntheticPair& p = Pair(1);
  const cv::Size size = p.image0.size();
  std::vector<Homography> out;
  for (int px = 0; px <= 5; ++px) {
    const Homography start = px == 0 ? p.truth : Perturb(p.truth, size, px, 100 + px);
    const RefineHomographyResult res = RefineHomography(p.image0, p.image1, start);
    EXPECT_TRUE(res.accepted) << px << " px: " << res.reason;
    out.push_back(res.H);
  }
  double worst = 0;
  for (size_t i = 0; i < out.size(); ++i)
    for (size_t j = i + 1; j < out.size(); ++j) worst = std::max(worst, MeanCornerError(out[i], out[j], size));
  std::cout << "[agree] starts 0-5 px from the truth: results within " << worst << " px of each other\n";
  EXPECT_LT(worst, 0.5);
}

TEST(AlignRefine, RefusesPairsThatDoNotMatch) {
  const SyntheticPair& a = Pair(1);
  const SyntheticPair& b = Pair(2);
  const cv::Size size = a.image0.size();
  cv::Mat noise(size, CV_8UC3);
  cv::RNG rng(5);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::Mat smooth_noise;
  cv::GaussianBlur(noise, smooth_noise, cv::Size(), 3);
  cv::normalize(smooth_noise, smooth_noise, 0, 255, cv::NORM_MINMAX);
  const cv::Mat flat(size, CV_8UC3, cv::Scalar(120, 130, 140));
  const Homography near_truth = a.truth * Translation(1.5, -2);
  struct Case {
    const char* what;
    cv::Mat image0, image1;
    Homography H;
  };
  const std::vector<Case> cases = {
      {"another scene's map", a.image0, b.map, near_truth},
      {"another scene, identity", b.map, a.image0, Homography::eye()},
      {"noise vs map", noise, a.map, Homography::eye()},
      {"smooth noise vs map", smooth_noise, a.map, Homography::eye()},
      {"map vs smooth noise", a.map, smooth_noise, Homography::eye()},
      {"flat vs map", flat, a.map, Homography::eye()},
      {"map vs flat", a.map, flat, Homography::eye()},
  };
  for (const auto& c : cases) {
    const RefineHomographyResult res = RefineHomography(c.image0, c.image1, c.H);
    std::cout << "[refuse] " << c.what << ": " << res.reason << "\n";
    EXPECT_FALSE(res.accepted) << c.what;
    EXPECT_TRUE(SameMatrix(res.H, c.H)) << c.what;
    EXPECT_FALSE(res.reason.empty()) << c.what;
  }
  const RefineHomographyResult flat_res = RefineHomography(flat, a.map, Homography::eye());
  EXPECT_NE(flat_res.reason.find("too little structure"), std::string::npos) << flat_res.reason;
}

TEST(AlignRefine, RefusesDegenerateAndOutOfBoundsProblems) {
  // A single straight edge cannot fix the shift along it.
  cv::Mat edge(480, 640, CV_8UC3, cv::Scalar(200, 200, 200));
  cv::rectangle(edge, cv::Rect(0, 0, 300, 480), cv::Scalar(20, 20, 20), -1);
  const Homography shift = Translation(1, 0.5);
  RefineHomographyResult res = RefineHomography(edge, edge, shift);
  EXPECT_FALSE(res.accepted);
  EXPECT_TRUE(SameMatrix(res.H, shift));
  EXPECT_NE(res.reason.find("degenerate"), std::string::npos) << res.reason;

  // A disc constrains every parameter enough: the shift is undone.
  cv::Mat disc(480, 640, CV_8UC3, cv::Scalar(200, 200, 200));
  cv::circle(disc, {320, 240}, 100, cv::Scalar(20, 20, 20), -1);
  res = RefineHomography(disc, disc, shift);
  EXPECT_TRUE(res.accepted) << res.reason;
  EXPECT_LT(MeanCornerError(res.H, Homography::eye(), disc.size()), 0.1);

  const SyntheticPair& p = Pair(1);
  const cv::Size size = p.image0.size();
  // Too large a correction: refused, the input kept.
  RefineHomographyOptions o;
  o.max_update_px = 2;
  const Homography five = Perturb(p.truth, size, 5.0, 3);
  res = RefineHomography(p.image0, p.image1, five, o);
  EXPECT_FALSE(res.accepted);
  EXPECT_TRUE(SameMatrix(res.H, five));
  EXPECT_NE(res.reason.find("moved the corners"), std::string::npos) << res.reason;
  // No overlap, a singular input: refused.
  res = RefineHomography(p.image0, p.image1, Translation(5000, 0));
  EXPECT_FALSE(res.accepted);
  EXPECT_NE(res.reason.find("overlap"), std::string::npos) << res.reason;
  const Homography singular = Homography::zeros();
  res = RefineHomography(p.image0, p.image1, singular);
  EXPECT_FALSE(res.accepted);
  EXPECT_TRUE(SameMatrix(res.H, singular));
}

TEST(AlignRefine, OptionsAreChecked) {
  EXPECT_NO_THROW(RefineHomographyOptions().Check());
  auto bad = [](auto change) {
    RefineHomographyOptions o;
    change(o);
    return o;
  };
  const std::vector<RefineHomographyOptions> cases = {
      bad([](auto& o) { o.levels = 0; }),
      bad([](auto& o) { o.levels = 9; }),
      bad([](auto& o) { o.min_level_side = 8; }),
      bad([](auto& o) { o.max_iterations = 0; }),
      bad([](auto& o) { o.converge_px = 0; }),
      bad([](auto& o) { o.feature_sigma = 0; }),
      bad([](auto& o) { o.feature_blur = -1; }),
      bad([](auto& o) { o.min_structure = 1; }),
      bad([](auto& o) { o.max_samples = 10; }),
      bad([](auto& o) { o.min_samples = 10; }),
      bad([](auto& o) { o.min_samples = o.max_samples + 1; }),
      bad([](auto& o) { o.loss_scale = 0; }),
      bad([](auto& o) { o.min_gain = 1; }),
      bad([](auto& o) { o.min_score = -1; }),
      bad([](auto& o) { o.max_update_px = 0; }),
      bad([](auto& o) { o.min_overlap = 0; }),
      bad([](auto& o) { o.min_overlap = 1.5; }),
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    EXPECT_THROW(cases[i].Check(), Error) << "case " << i;
  }
  try {
    cases[0].Check();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("levels"), std::string::npos) << e.what();
  }
  const SyntheticPair& p = Pair(1);
  EXPECT_THROW(RefineHomography(p.image0, p.image1, p.truth, cases[4]), Error);
  EXPECT_THROW(RefineHomography(cv::Mat(), p.image1, p.truth), Error);
}

TEST(AlignRefine, HuberLossAndOneLevelAlsoWork) {
  const SyntheticPair& p = Pair(3);
  const cv::Size size = p.image0.size();
  const Homography start = Perturb(p.truth, size, 3.0, 77);
  RefineHomographyOptions o;
  o.loss = RobustLoss::kHuber;
  o.loss_scale = 0.1;
  RefineHomographyResult res = RefineHomography(p.image0, p.image1, start, o);
  EXPECT_TRUE(res.accepted) << res.reason;
  EXPECT_LT(MeanCornerError(res.H, p.truth, size), kSyntheticOptimumPx);
  o = RefineHomographyOptions();
  o.levels = 1;
  res = RefineHomography(p.image0, p.image1, start, o);
  EXPECT_TRUE(res.accepted) << res.reason;
  EXPECT_LT(MeanCornerError(res.H, p.truth, size), kSyntheticOptimumPx);
}

TEST(AlignScore, PeaksAtTheAlignment) {
  const SyntheticPair& p = Pair(1);
  cv::Mat warped_map;
  cv::warpPerspective(p.map, warped_map, cv::Mat(p.T), p.map.size());
  const cv::Mat f0 = StructureFeatures(warped_map, 0.7, 1.0), f1 = StructureFeatures(p.map, 0.7, 1.0);
  int count = 0;
  const double at = StructureScore(f0, f1, p.truth, 6, &count);
  EXPECT_GT(at, 0.6);
  EXPECT_GT(count, 100000);
  EXPECT_LT(StructureScore(f0, f1, p.truth * Translation(2, 0), 6), at - 0.1);
  EXPECT_EQ(StructureScore(f0, f1, Translation(5000, 0), 6, &count), 0.0);
  EXPECT_EQ(count, 0);
  EXPECT_THROW(StructureScore(cv::Mat(8, 8, CV_32F), f1, p.truth), Error);
}

// `image` moved by (dx, dy) px: image0's pixel p lies at p + (dx, dy) in the result.
cv::Mat Shifted(const cv::Mat& image, double dx, double dy) {
  cv::Mat out;
  cv::warpAffine(image, out, cv::Matx23d(1, 0, dx, 0, 1, dy), image.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  return out;
}

TEST(AlignShift, FindsAKnownShiftWithinAModalityAndAcrossOne) {
  SceneOptions o;
  o.size = cv::Size(320, 256);
  const SyntheticScene scene = GenerateScene(o);
  // Same modality: the shift itself, to a fraction of a pixel, whatever H the shift composes with.
  const cv::Point2d t = BestShift(scene.map, Shifted(scene.map, 2.5, -3.0), Homography::eye(), 6);
  EXPECT_NEAR(t.x, 2.5, 0.25);
  EXPECT_NEAR(t.y, -3.0, 0.25);
  const Homography h = Translation(-1, 2);
  const cv::Point2d u = BestShift(scene.map, Shifted(scene.map, 1, 0), h, 6);  // truth: Translation(1, 0)
  EXPECT_NEAR(u.x, 2.0, 0.25);
  EXPECT_NEAR(u.y, -2.0, 0.25);
  // Aerial against map: the shift plus the structure optimum's own offset (kSyntheticOptimumPx).
  const cv::Point2d v = BestShift(scene.aerial, Shifted(scene.map, 0, 3), Homography::eye(), 6);
  EXPECT_LT(std::hypot(v.x, v.y - 3), kSyntheticOptimumPx);
  // A shift beyond the radius ends on the search's edge; nothing to align gives (0, 0).
  const cv::Point2d w = BestShift(scene.map, Shifted(scene.map, 0, 5), Homography::eye(), 2);
  EXPECT_EQ(w.y, 2.0);
  const cv::Mat flat(64, 64, CV_8U, cv::Scalar(90));
  EXPECT_EQ(BestShift(flat, flat, Homography::eye(), 3), cv::Point2d(0, 0));
  EXPECT_THROW(BestShift(scene.map, scene.map, Homography::eye(), 0), Error);
  EXPECT_THROW(BestShift(cv::Mat(), scene.map, Homography::eye(), 3), Error);
}

// ../shared/data/README.md: SRIF Optical-Map's ground truth is about 2 px off vertically (dy +1 to
// +6 px, mean 2.5, over pairs 1-150, by a whole-image search of the same features). The training
// pairs 1-10 show it: the median shift is 1-5 px down and under 1 px sideways.
TEST(AlignShift, SrifOpticalMapGroundTruthIsOffVertically) {
  MAPGLUE_REQUIRE_SHARED(dir, "srif/Optical-Map");
  const Dataset ds = SelectPairs(OpenDataset("srif:" + dir), "1-10");
  ASSERT_EQ(ds.pairs.size(), 10u);
  std::vector<double> xs, ys;
  for (const auto& pair : ds.pairs) {
    const cv::Point2d t = BestShift(LoadImage(pair.path0).Gray(), LoadImage(pair.path1).Gray(), pair.H_1_from_0, 8);
    std::cout << "[srif] " << pair.name << ": shift (" << t.x << ", " << t.y << ")\n";
    xs.push_back(std::abs(t.x)), ys.push_back(t.y);
  }
  std::nth_element(xs.begin(), xs.begin() + 5, xs.end());
  std::nth_element(ys.begin(), ys.begin() + 5, ys.end());
  EXPECT_LT(xs[5], 1.0);
  EXPECT_GT(ys[5], 1.0);
  EXPECT_LT(ys[5], 5.0);
}

// NIR-VIS-RS, validation positions 58-72 (Desert 2-8, Mountain 1-8 in the sorted scene folders).
// Measured on all of 1-72 with this refinement and, independently, with annotate's patch matcher
// (RefineTile): on Aerial (1-40) both stay within ~0.5 px of the ground truth, but on City, Coast,
// Desert and Mountain both move 1-8 px away from it, to within ~0.1-1.5 px of each other, with a
// markedly higher NCC (e.g. Desert/pair4: 4.78 px from the ground truth, 0.07 px from the patch
// matcher's answer, NCC 0.59 -> 0.68). Those ground truths are off by that much, so "within 1.5 px
// of the ground truth" is a test of the data there. The known-answer test uses position 69
// (Mountain/pair5), whose ground truth both methods put within ~0.9-2 px; the other pairs are
// checked for what the refinement controls: from 3 px off it reaches the pose it reaches from the
// ground truth itself, or keeps its input.
TEST(AlignRealPair, NirVisPerturbedGroundTruth) {
  MAPGLUE_REQUIRE_SHARED(dir, "nir-vis-rs");
  const Dataset ds = SelectPairs(OpenDataset("nirvis:" + dir), "69");
  ASSERT_EQ(ds.pairs.size(), 1u);
  const ImagePair& pair = ds.pairs[0];
  const Image i0 = LoadImage(pair.path0), i1 = LoadImage(pair.path1);
  for (uint64_t seed : {1, 2}) {
    const Homography start = Perturb(pair.H_1_from_0, i0.size(), 3.0, seed);
    const RefineHomographyResult res = RefineHomography(i0.rgb, i1.rgb, start);
    const double err = MeanCornerError(res.H, pair.H_1_from_0, i0.size());
    std::cout << "[nirvis] " << pair.name << ": 3.00 px -> " << err << " px (accepted " << res.accepted << ", NCC "
              << res.score_before << " -> " << res.score_after << ") " << res.reason << "\n";
    if (res.accepted) {
      EXPECT_LT(err, 1.5);
    } else {
      EXPECT_TRUE(SameMatrix(res.H, start));
    }
  }
}

TEST(AlignRealPair, NirVisValidationPairsConvergeOrKeepTheirInput) {
  MAPGLUE_REQUIRE_SHARED(dir, "nir-vis-rs");
  const Dataset ds = SelectPairs(OpenDataset("nirvis:" + dir), "58-72");
  ASSERT_EQ(ds.pairs.size(), 15u);
  int accepted = 0;
  for (const auto& pair : ds.pairs) {
    const Image i0 = LoadImage(pair.path0), i1 = LoadImage(pair.path1);
    const RefineHomographyResult from_truth = RefineHomography(i0.rgb, i1.rgb, pair.H_1_from_0);
    const Homography start = Perturb(pair.H_1_from_0, i0.size(), 3.0, 7);
    const RefineHomographyResult res = RefineHomography(i0.rgb, i1.rgb, start);
    std::cout << "[nirvis] " << pair.name << ": from the ground truth "
              << MeanCornerError(from_truth.H, pair.H_1_from_0, i0.size()) << " px away; from 3 px off "
              << MeanCornerError(res.H, pair.H_1_from_0, i0.size()) << " px away, "
              << MeanCornerError(res.H, from_truth.H, i0.size()) << " px from the former (accepted " << res.accepted
              << ") " << res.reason << "\n";
    if (!res.accepted) {
      EXPECT_TRUE(SameMatrix(res.H, start)) << pair.name;
      continue;
    }
    ++accepted;
    EXPECT_GT(res.score_after, res.score_before) << pair.name;
    if (from_truth.accepted) {
      EXPECT_LT(MeanCornerError(res.H, from_truth.H, i0.size()), 0.5) << pair.name;
    }
  }
  EXPECT_GE(accepted, 10);
}

}  // namespace
}  // namespace mapglue
