// Structure scores and dense refinement on real pairs turned by any angle: the doubled-angle
// fields of a turned image are turned by twice the angle, and every comparison under an H must
// read them in image0's frame (align/refine_homography.cc, Turn). A pair and the same pair with
// image1 turned about its centre must score alike and refine to the same H.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <string>
#include <vector>

#include "mapglue/align/refine_homography.h"
#include "mapglue/align/structure.h"
#include "mapglue/data/dataset.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/io/image.h"
#include "test_util.h"

namespace mapglue {
namespace {

struct RealPair {
  std::string name;
  cv::Mat image0, image1;  // image0: a centred crop, so every turn of image1 still covers it
  Homography H;            // image0 (crop) pixels -> image1 pixels
  // Whether the refinement has one optimum here to compare turned runs at. On the SAR pair it does
  // not: from 3 px off the optimum it moves about 8 px (to 8.7 px from it upright), so only the
  // score is compared there.
  bool refines = true;
};

// Image0 cropped to `fraction` of its size about the point that H maps to image1's centre (so the
// crop maps inside the disc that every turn of image1 about its centre keeps), H moved to the crop.
RealPair Cropped(const std::string& name, const cv::Mat& i0, const cv::Mat& i1, const Homography& H, double fraction) {
  const int w = static_cast<int>(i0.cols * fraction), h = static_cast<int>(i0.rows * fraction);
  const cv::Point2d c = Project(Invert(H), cv::Point2d((i1.cols - 1) / 2.0, (i1.rows - 1) / 2.0));
  const int x = std::clamp(static_cast<int>(std::lround(c.x - w / 2.0)), 0, i0.cols - w);
  const int y = std::clamp(static_cast<int>(std::lround(c.y - h / 2.0)), 0, i0.rows - h);
  RealPair p;
  p.name = name;
  p.image0 = i0(cv::Rect(x, y, w, h)).clone();
  p.image1 = i1;
  p.H = Normalize(H * Translation(x, y));
  return p;
}

// SRIF training pairs of three modalities and one NIR-VIS-RS training pair (ground truth), and
// the asset pair sar-visible L3/R3 (its reference registration, which is itself turned 90 deg).
std::vector<RealPair> Pairs() {
  std::vector<RealPair> out;
  const struct {
    const char* dir;
    const char* spec;
    const char* pairs;
  } sets[] = {{"srif/Optical-Map", "srif:", "5"},
              {"srif/Optical-Infrared", "srif:", "3"},
              {"srif/Optical-Optical", "srif:", "7"},
              {"nir-vis-rs", "nirvis:", "12"}};
  for (const auto& s : sets) {
    const std::string dir = test::SharedData(s.dir);
    if (dir.empty()) continue;
    const Dataset ds = SelectPairs(OpenDataset(s.spec + dir), s.pairs);
    for (const auto& pair : ds.pairs)
      out.push_back(Cropped(pair.name, LoadImage(pair.path0).Gray(), LoadImage(pair.path1).Gray(), pair.H_1_from_0,
                            0.5));
  }
  const std::string assets = test::SharedData("demo/mapglue-assets");
  if (!assets.empty()) {
    const nlohmann::json ref = test::ReadJson(assets + "/reference.json")["pairs"]["sar-visible-L3"];
    Homography H;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) H(r, c) = ref["H_1_from_0"][r][c].get<double>();
    out.push_back(Cropped("sar-visible-L3", LoadImage(assets + "/sar-visible/L3.png").Gray(),
                          LoadImage(assets + "/sar-visible/R3.png").Gray(), H, 0.5));
    out.back().refines = false;
  }
  return out;
}

// image1 turned by `deg` about its centre (same canvas; the corners it loses lie outside what
// image0's crop maps to; bicubic, so the resampling blurs its structure little), and the rotation
// R that maps image1 pixels to the turned image's.
cv::Mat Turned(const cv::Mat& image1, double deg, Homography* R) {
  *R = SimilarityAboutCentre(image1.size(), deg, 1.0, 0, 0);
  cv::Mat out;
  cv::warpPerspective(image1, out, cv::Mat(*R), image1.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
  return out;
}

double Score(const cv::Mat& i0, const cv::Mat& i1, const Homography& H) {
  const RefineHomographyOptions o;
  const int guard = StructureGuard(o.feature_sigma, o.feature_blur);
  return StructureScore(StructureFeatures(i0, o.feature_sigma, o.feature_blur),
                        StructureFeatures(i1, o.feature_sigma, o.feature_blur), H, guard);
}

TEST(AlignTurned, ScoreAndRefinementTurnWithThePair) {
  const std::vector<RealPair> pairs = Pairs();
  if (pairs.empty()) GTEST_SKIP() << test::AbsentFromShared("data");
  for (const RealPair& p : pairs) {
    // Upright reference: the score at H, and the refinement from 3 px off the structure optimum
    // (where the refinement from H settles; a reference H can sit several px from it).
    const RefineHomographyResult at_h = RefineHomography(p.image0, p.image1, p.H);
    const Homography optimum = at_h.accepted ? at_h.H : p.H;
    std::mt19937_64 rng(3);
    const Homography start = Normalize(test::PerturbCorners(optimum, p.image0.size(), 3.0, rng));
    const double upright = Score(p.image0, p.image1, p.H);
    const RefineHomographyResult ref = RefineHomography(p.image0, p.image1, start);
    std::cout << "[turned] " << p.name << ": upright NCC " << upright << ", refined (accepted " << ref.accepted
              << ") " << MeanCornerError(ref.H, optimum, p.image0.size()) << " px from the optimum\n";
    EXPECT_GT(upright, 0.1) << p.name;
    double worst_score = 0, worst_refine = 0;
    for (int deg = 15; deg < 360; deg += 15) {
      Homography R;
      const cv::Mat turned = Turned(p.image1, deg, &R);
      const double s = Score(p.image0, turned, R * p.H);
      EXPECT_NEAR(s, upright, 0.02) << p.name << " turned " << deg << " deg";
      worst_score = std::max(worst_score, std::abs(s - upright));
      if (!p.refines) continue;
      const RefineHomographyResult res = RefineHomography(p.image0, turned, R * start);
      EXPECT_EQ(res.accepted, ref.accepted) << p.name << " turned " << deg << " deg: " << res.reason;
      if (res.accepted && ref.accepted) {
        const double apart = MeanCornerError(Invert(R) * res.H, ref.H, p.image0.size());
        EXPECT_LT(apart, 0.5) << p.name << " turned " << deg << " deg";
        worst_refine = std::max(worst_refine, apart);
      }
    }
    std::cout << "[turned] " << p.name << ": over 15-345 deg the score moves at most " << worst_score
              << " and the refinement ends at most " << worst_refine << " px from the upright one\n";
  }
}

// An image against its own copy turned by 90 deg scores as it does upright (the fields' vectors
// flip sign there: read unturned, a right H scores about -1).
TEST(AlignTurned, AnImageAgainstItsQuarterTurnScoresNearOne) {
  MAPGLUE_REQUIRE_SHARED(dir, "srif/Optical-Optical");
  const Dataset ds = SelectPairs(OpenDataset("srif:" + dir), "2");
  const cv::Mat image = LoadImage(ds.pairs.at(0).path0).Gray();
  Homography R;
  const cv::Mat turned = Turned(image, 90, &R);
  const double s = Score(image, turned, R);
  EXPECT_GT(s, 0.9);
  Homography R45;
  const cv::Mat half = Turned(image, 45, &R45);
  EXPECT_GT(Score(image(cv::Rect(64, 64, 128, 128)), half, R45 * Translation(64, 64)), 0.6);
}

}  // namespace
}  // namespace mapglue
