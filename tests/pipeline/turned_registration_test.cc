// Registration in every orientation: the rotation search's order of preference, real pairs turned
// every 15 deg through `mapglue match`'s pipeline (ImageMatcher), and the published asset pairs
// against their reference registrations (../shared/data/demo/mapglue-assets/reference.json).
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "mapglue/data/dataset.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/mapglue.h"
#include "mapglue/pipeline/method.h"
#include "mapglue/pipeline/model.h"
#include "mapglue/pipeline/pipeline.h"
#include "test_util.h"

namespace mapglue {
namespace {

TEST(RankByEvidence, StrongestFirstWithTheUprightOneWithinItsShare) {
  // The asset pair map-visible L1/R1: the right upright candidate (-45.2) against a wrong quarter
  // turn (-50.5) goes first at a share of 0.8, not at 0.9.
  EXPECT_EQ(RankByEvidence({-45.2, -50.5, -3}, {true, true, true}, 0.8), (std::vector<size_t>{0, 1, 2}));
  EXPECT_EQ(RankByEvidence({-45.2, -50.5, -3}, {true, true, true}, 0.9), (std::vector<size_t>{1, 0, 2}));
  // A turned pair's right candidate far ahead of the upright one keeps the lead.
  EXPECT_EQ(RankByEvidence({-60, -20, -400, -90}, {true, true, true, true}, 0.8), (std::vector<size_t>{2, 3, 0, 1}));
  // Unusable candidates are left out, the upright one too.
  EXPECT_EQ(RankByEvidence({-500, -20, -40}, {false, true, true}, 0.8), (std::vector<size_t>{2, 1}));
  EXPECT_TRUE(RankByEvidence({0, 0}, {false, false}, 0.8).empty());
  EXPECT_THROW(RankByEvidence({-1}, {true, false}, 0.8), Error);
}

// image turned by `deg` about its centre on a canvas that holds all of it, as a new image (a user's
// turned file: its own pixels are its input pixels), and the map from the image's pixels to its.
Image TurnedImage(const Image& image, double deg, Homography* R) {
  Image turned = RotateImage(image, deg, R);
  turned.original_size = turned.size();
  turned.from_original = cv::Matx33d::eye();
  return turned;
}

double CornerErrorToTruth(const MatchResult& r, const Homography& truth, const cv::Size& size0) {
  return r.success ? MeanCornerError(r.H, truth, size0) : std::numeric_limits<double>::infinity();
}

// A real NIR-VIS-RS training pair with image1 turned every 15 deg over 0-345: SIFT through the
// whole of `match`'s pipeline (verification included) registers each within 3 px of the turned
// ground truth, and the verification score turns with the pair.
TEST(TurnedRegistration, ARealPairRegistersInEveryOrientation) {
  MAPGLUE_REQUIRE_SHARED(dir, "nir-vis-rs");
  const Dataset ds = SelectPairs(OpenDataset("nirvis:" + dir), "12");
  ASSERT_EQ(ds.pairs.size(), 1u);
  const Image image0 = LoadImage(ds.pairs[0].path0), image1 = LoadImage(ds.pairs[0].path1);
  MatchOptions o;
  o.method = "sift";
  ImageMatcher matcher(o);
  const MatchResult upright = matcher.Match(image0, image1);
  ASSERT_TRUE(upright.success) << upright.failure;
  ASSERT_LT(CornerErrorToTruth(upright, ds.pairs[0].H_1_from_0, image0.size()), 3.0);
  int registered = 0;
  for (int deg = 0; deg < 360; deg += 15) {
    Homography R;
    const Image turned = TurnedImage(image1, deg, &R);
    const MatchResult r = matcher.Match(image0, turned);
    const double error = CornerErrorToTruth(r, R * ds.pairs[0].H_1_from_0, image0.size());
    std::cout << "[turned] " << deg << " deg: " << (r.success ? "registered" : r.failure) << ", " << error
              << " px, verification " << r.verification_score << " (upright " << upright.verification_score << ")\n";
    EXPECT_TRUE(r.success) << deg << " deg: " << r.failure;
    EXPECT_LT(error, 3.0) << deg << " deg";
    EXPECT_NEAR(r.verification_score, upright.verification_score, 0.1) << deg << " deg";
    registered += r.success && error < 3.0;
  }
  EXPECT_EQ(registered, 24);
}

Homography ReferenceH(const nlohmann::json& entry) {
  Homography H;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) H(r, c) = entry["H_1_from_0"][r][c].get<double>();
  return H;
}

// The default `match` (the shipped model with SIFT) on the published asset pairs that the
// rotation search and the ensemble used to lose: map-visible L1/R1 (north-up; a weak wrong quarter
// turn out-scored the upright candidate), day-night L2/R2 (a SIFT estimate with too few inliers
// was kept over the learned member's) and sar-visible L3/R3 (a right 90 deg candidate refused by
// a structure check that did not turn), and sar-visible L2/R2, turned 180 deg, whose right
// registration scores 0.099, under VerifyOptions::sure_score, with matches 6.8x as strong as any
// other orientation's. Each within the reference's 8 px tolerance.
TEST(TurnedRegistration, AssetPairsRegisterWithTheDefault) {
  if (DefaultModelPath("fastmapglue").empty()) GTEST_SKIP() << "weights/fastmapglue.safetensors is absent; skipped";
  MAPGLUE_REQUIRE_SHARED(dir, "demo/mapglue-assets");
  const nlohmann::json ref = test::ReadJson(dir + "/reference.json")["pairs"];
  ImageMatcher matcher;
  for (const char* name : {"map-visible-L1", "day-night-L2", "sar-visible-L3", "sar-visible-L2"}) {
    const nlohmann::json& e = ref[name];
    const std::string path0 = dir + "/" + e["image0"].get<std::string>();
    const std::string path1 = dir + "/" + e["image1"].get<std::string>();
    const MatchResult r = matcher.Match(path0, path1);
    const double error = CornerErrorToTruth(r, ReferenceH(e), LoadImage(path0).size());
    std::cout << "[assets] " << name << ": " << (r.success ? "registered" : r.failure) << " by " << r.method << ", "
              << r.num_inliers << " inliers, " << error << " px from the reference, " << r.seconds.total << " s\n";
    EXPECT_TRUE(r.success) << name << ": " << r.failure;
    EXPECT_LT(error, 8.0) << name;
  }
}

// Asset pair map-visible L2/R2, a map turned 180 deg that the model does not register: under
// every H it finds, the map's main road lies 60-200 px from the photo's. Its best answer verified
// at a structure NCC of 0.070 while its matches backed another orientation more strongly; the
// default refuses it (and the other finalist, which the structure check refuses) rather than
// report a false success.
TEST(TurnedRegistration, AnAmbiguousMapRegistrationIsRefused) {
  if (DefaultModelPath("fastmapglue").empty()) GTEST_SKIP() << "weights/fastmapglue.safetensors is absent; skipped";
  MAPGLUE_REQUIRE_SHARED(dir, "demo/mapglue-assets");
  const MatchResult r = ImageMatcher().Match(dir + "/map-visible/L2.png", dir + "/map-visible/R2.png");
  std::cout << "[assets] map-visible-L2: " << (r.success ? "registered" : r.failure) << "\n";
  EXPECT_FALSE(r.success);
  EXPECT_NE(r.failure.find("not verified"), std::string::npos) << r.failure;
}

// Asset pair day-night L1/R1: every orientation is weak at the pass (log10 NFA -58 for the image
// as given, the next about -34), so no candidate stops it. The upright finalist verifies after
// its re-match; the second one, under finalist_share of its evidence, is not re-matched, and the
// answer is the one that re-matching both gives.
TEST(TurnedRegistration, AWeakerFinalistIsNotRematchedOnceOneVerifies) {
  if (DefaultModelPath("fastmapglue").empty()) GTEST_SKIP() << "weights/fastmapglue.safetensors is absent; skipped";
  MAPGLUE_REQUIRE_SHARED(dir, "demo/mapglue-assets");
  LoadOptions load;
  load.max_side = MatchOptions{}.max_side;
  const Image image0 = LoadImage(dir + "/day-night/L1.png", load), image1 = LoadImage(dir + "/day-night/R1.png", load);
  const auto method = MakeMethod("fastmapglue");
  RegistrationOptions o = MatchRegistration(MatchOptions{}, "fastmapglue");
  const auto finalists = [](const PairResult& r) {
    int n = 0;
    for (const RotationCandidate& c : r.rotations) n += c.finalist;
    return n;
  };
  o.finalist_share = 0;
  const PairResult both = RegisterPair(*method, image0, image1, o);
  o.finalist_share = RegistrationOptions{}.finalist_share;
  const PairResult one = RegisterPair(*method, image0, image1, o);
  ASSERT_TRUE(both.homography.success);
  ASSERT_TRUE(one.homography.success);
  EXPECT_EQ(both.rotations.size(), 8u);
  EXPECT_EQ(finalists(both), 2);
  EXPECT_EQ(finalists(one), 1);
  EXPECT_EQ(one.rotation_deg, both.rotation_deg);
  EXPECT_LT(MeanCornerError(one.homography.H, both.homography.H, image0.size()), 1.0);
}

}  // namespace
}  // namespace mapglue
