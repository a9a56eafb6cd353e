#include "mapglue/pipeline/method.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/pipeline/model.h"
#include "mapglue/pipeline/pipeline.h"
#include "test_util.h"

namespace mapglue {
namespace {

TEST(Method, RegistryKnowsTheBaselinesAndNamesTheUnknown) {
  const auto names = MethodNames();
  ASSERT_GE(names.size(), 3u);
  for (const auto& n : {"sift", "orb", "akaze"}) EXPECT_EQ(MakeMethod(n)->name(), n);
  // Learned methods refuse to run without weights, and say so.
  try {
    MakeMethod("ses-mnn");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("needs a weights file"), std::string::npos) << e.what();
  }
  try {
    MakeMethod("superglue");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("superglue"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("sift"), std::string::npos);
  }
  MethodOptions bad;
  bad.device = "tpu";
  EXPECT_THROW(MakeMethod("sift", bad), Error);
}

TEST(Method, EveryBaselineRegistersARotatedPair) {
  SceneOptions o;
  o.size = {480, 360};
  const cv::Mat aerial = GenerateScene(o).aerial;
  const Homography h = Translation(240, 180) * Homography{0.87, -0.5, 0, 0.5, 0.87, 0, 0, 0, 1} * Translation(-240, -180);
  cv::Mat rotated;
  cv::warpPerspective(aerial, rotated, cv::Mat(h), aerial.size());
  for (const auto& name : {"sift", "orb", "akaze"}) {
    auto method = MakeMethod(name);
    const PairResult r = MatchPair(*method, ImageFromRgb(aerial), ImageFromRgb(rotated));
    ASSERT_TRUE(r.homography.success) << name << ": " << r.homography.failure;
    EXPECT_LT(MeanCornerError(r.homography.H, h, aerial.size()), 3.0) << name;
    EXPECT_EQ(r.points0.size(), r.matches.size());
    EXPECT_GE(r.times.total(), r.times.match);
  }
}

TEST(Method, SesMnnTakesTheSuperPointOfAModelFile) {
  // A mapglue model file holds superpoint.* and matcher.*: ses-mnn uses its SuperPoint alone, with
  // the same weights (so the same keypoints) as the learned method built from that file.
  const std::string path = test::TempDir("ses-mnn-model") + "/model.safetensors";
  ModelConfig config = ModelConfig::Named("fastmapglue");
  config.matcher.n_layers = 1;
  WriteInitialModel(path, config, 3);
  MethodOptions o;
  o.weights = path;
  o.max_keypoints = 256;
  auto mnn = MakeMethod("ses-mnn", o);
  auto learned = MakeMethod("fastmapglue", o);
  SceneOptions scene;
  scene.size = {192, 160};
  const Image image = ImageFromRgb(GenerateScene(scene).aerial);
  const PairResult a = MatchPair(*mnn, image, image), b = MatchPair(*learned, image, image);
  ASSERT_GT(a.features0.size(), 0u);
  EXPECT_EQ(a.features0.size(), b.features0.size());
  // Mutual nearest neighbours of an image with itself pair every keypoint with itself.
  EXPECT_EQ(a.matches.size(), a.features0.size());
}

}  // namespace
}  // namespace mapglue
