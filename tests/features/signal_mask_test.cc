// Keypoints only where the image has signal (features/signal_mask.h): for every extractor, none on
// a black image, none on nodata or within the margin of its edge, and few lost on real imagery.
#include <torch/torch.h>

#include "mapglue/features/signal_mask.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <memory>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/features/classical.h"
#include "mapglue/features/superpoint.h"
#include "mapglue/features/superpoint_extractor.h"
#include "mapglue/pipeline/model.h"
#include "test_util.h"

namespace mapglue {
namespace {

// An extractor under test, and for SuperPoint-type ones the selection parameters (to select the
// keypoints again without the mask).
struct Named {
  std::string name;
  std::unique_ptr<Extractor> extractor;
  SuperPointExtractor* superpoint = nullptr;
  KeypointConfig config;
};

// SIFT, ORB, AKAZE; the shipped model's SES when installed; SES and SuperPoint NMS on the parity
// fixture's random weights when present (they fire everywhere, so they test the mask hard).
std::vector<Named> AllExtractors() {
  std::vector<Named> all;
  for (auto [kind, name] : {std::pair{ClassicalKind::kSift, "sift"}, std::pair{ClassicalKind::kOrb, "orb"},
                            std::pair{ClassicalKind::kAkaze, "akaze"}}) {
    ClassicalOptions o;
    o.kind = kind;
    Named e;
    e.name = name;
    e.extractor = MakeClassicalExtractor(o);
    all.push_back(std::move(e));
  }
  auto add_superpoint = [&](const std::string& name, const SuperPointOptions& o, const SafeTensors& file) {
    auto e = std::make_unique<SuperPointExtractor>(o, file);
    SuperPointExtractor* raw = e.get();
    all.push_back({name, std::move(e), raw, o.keypoints});
  };
  if (const std::string path = DefaultModelPath("fastmapglue"); !path.empty()) {
    const SafeTensors file = ReadSafetensors(path);
    SuperPointOptions o;
    o.keypoints = ReadModelConfig(file).keypoints;
    o.prefix = SuperPointPrefix(file);
    add_superpoint("fastmapglue-ses", o, file);
  }
  if (const SafeTensors* fixture = test::SharedFixture("superpoint.safetensors")) {
    SafeTensors weights;
    for (const auto& [name, tensor] : fixture->tensors)
      if (name.rfind("conv", 0) == 0) weights.tensors[name] = tensor;
    for (const bool ses : {true, false}) {
      SuperPointOptions o;
      o.keypoints.ses = ses;
      add_superpoint(ses ? "random-ses" : "random-superpoint", o, weights);
    }
  }
  return all;
}

// The keypoints `e` gives without the signal mask: the same detector and budget, unfiltered.
std::vector<cv::Point2f> UnmaskedKeypoints(const Named& e, const Image& image) {
  std::vector<cv::Point2f> points;
  if (e.superpoint) {
    DenseMaps dense;
    e.superpoint->Extract(image, &dense);
    const torch::Tensor gray = RgbToGray(RgbToTensor(image.rgb))[0][0];
    const SelectedKeypoints s =
        DetectKeypoints(ToTorch(dense.scores), gray, e.config, e.config.detection_threshold, 2048);
    const auto kp = s.keypoints.accessor<float, 2>();
    for (int64_t i = 0; i < s.keypoints.size(0); ++i) points.emplace_back(kp[i][0], kp[i][1]);
    return points;
  }
  cv::Ptr<cv::Feature2D> detector = e.name == "sift"  ? cv::Ptr<cv::Feature2D>(cv::SIFT::create(0))
                                    : e.name == "orb" ? cv::Ptr<cv::Feature2D>(cv::ORB::create(2048))
                                                      : cv::Ptr<cv::Feature2D>(cv::AKAZE::create());
  std::vector<cv::KeyPoint> keypoints;
  detector->detect(image.Gray(), keypoints);
  cv::KeyPointsFilter::retainBest(keypoints, 2048);
  if (keypoints.size() > 2048) keypoints.resize(2048);
  for (const auto& k : keypoints) points.push_back(k.pt);
  return points;
}

// A textured 320 x 240 scene.
cv::Mat SceneRgb() {
  SceneOptions o;
  o.size = {320, 240};
  return GenerateScene(o).aerial;
}

// Chebyshev distance in whole pixels from p (rounded) to the rectangle r (0 inside it).
int DistanceTo(const cv::Point2f& p, const cv::Rect& r) {
  const int x = static_cast<int>(std::lround(p.x)), y = static_cast<int>(std::lround(p.y));
  const int dx = std::max({r.x - x, 0, x - (r.x + r.width - 1)});
  const int dy = std::max({r.y - y, 0, y - (r.y + r.height - 1)});
  return std::max(dx, dy);
}

TEST(SignalMask, BlackAndConstantImagesHaveNoSignal) {
  for (const int value : {0, 128, 255}) {
    const Image image = ImageFromRgb(cv::Mat(240, 320, CV_8UC3, cv::Scalar::all(value)));
    EXPECT_EQ(cv::countNonZero(SignalMask(image)), 0) << value;
  }
}

TEST(SignalMask, KeepsClearOfTheImageEdgesAndOfNodata) {
  Image image = ImageFromRgb(SceneRgb());
  const cv::Rect hole(100, 60, 80, 50);
  image.valid = cv::Mat(image.size(), CV_8UC1, cv::Scalar(255));
  image.valid(hole).setTo(0);
  SignalOptions o;
  o.min_contrast = 0;  // the margins alone
  const cv::Mat mask = SignalMask(image, o);
  for (int y = 0; y < mask.rows; ++y) {
    for (int x = 0; x < mask.cols; ++x) {
      const int to_edge = std::min({x, y, mask.cols - 1 - x, mask.rows - 1 - y});
      const int to_hole = DistanceTo(cv::Point2f(x, y), hole);
      const bool expected = to_edge >= o.margin && to_hole > o.margin;
      ASSERT_EQ(mask.at<uchar>(y, x) != 0, expected) << "pixel " << x << ", " << y;
    }
  }
}

TEST(SignalMask, FlatFillsHaveNoSignalAndTheStepBetweenThemHas) {
  // Two map fills six gray levels apart, with a little noise as a JPEG leaves: the step between
  // them has signal across the contrast window, the fills' insides have none.
  cv::Mat fills(120, 160, CV_32F, cv::Scalar(236)), noise(120, 160, CV_32F);
  fills.colRange(80, 160).setTo(242);
  cv::RNG(7).fill(noise, cv::RNG::NORMAL, 0, 0.5);
  cv::Mat gray, rgb;
  cv::Mat(fills + noise).convertTo(gray, CV_8U);
  cv::cvtColor(gray, rgb, cv::COLOR_GRAY2RGB);
  const SignalOptions o;
  const cv::Mat mask = SignalMask(ImageFromRgb(rgb), o);
  for (int x = 0; x < 160; ++x) {
    const bool near_step = x >= 80 - o.contrast_radius && x < 80 + o.contrast_radius;
    EXPECT_EQ(mask.at<uchar>(60, x) != 0, near_step) << "column " << x;
  }
  EXPECT_THROW(SignalMask(ImageFromRgb(rgb), SignalOptions{-1}), Error);
  Image mismatched = ImageFromRgb(rgb);
  mismatched.valid = cv::Mat(10, 10, CV_8UC1, cv::Scalar(255));
  EXPECT_THROW(SignalMask(mismatched), Error);
}

TEST(SignalMask, OnSignalReadsTheNearestPixel) {
  cv::Mat mask(10, 10, CV_8UC1, cv::Scalar(0));
  mask.at<uchar>(4, 6) = 255;
  EXPECT_TRUE(OnSignal(mask, {6.4f, 3.6f}));
  EXPECT_FALSE(OnSignal(mask, {6.6f, 4.0f}));
  EXPECT_FALSE(OnSignal(mask, {-3.f, 4.f}));
  EXPECT_FALSE(OnSignal(mask, {6.f, 40.f}));
  EXPECT_EQ(OnSignalIndices(mask, {{0, 0}, {6, 4}, {6.2f, 4.3f}}), (std::vector<int>{1, 2}));
}

TEST(SignalKeypoints, BlackImageGivesNoKeypointsForEveryMethod) {
  const Image black = ImageFromRgb(cv::Mat(240, 320, CV_8UC3, cv::Scalar::all(0)));
  for (const Named& e : AllExtractors()) {
    const Features f = e.extractor->Extract(black);
    EXPECT_EQ(f.size(), 0u) << e.name;
    EXPECT_EQ(f.descriptors.rows, 0) << e.name;
    // Without the mask the learned ones do fire on black (the reason for the rule).
    if (e.superpoint) std::cout << "  " << e.name << " on black without the mask: " << UnmaskedKeypoints(e, black).size() << "\n";
  }
}

// An RGBA PNG with a transparent hole filled black (as fill looks), and a transparent strip along
// the left edge: through LoadImage, no method puts a keypoint on either or within the margin of
// their edges, or within the margin of the image's edges.
TEST(SignalKeypoints, NoKeypointOnNodataOrWithinTheMarginOfItsEdge) {
  cv::Mat bgra;
  cv::cvtColor(SceneRgb(), bgra, cv::COLOR_RGB2BGRA);
  const cv::Rect hole(120, 70, 90, 80), strip(0, 0, 40, 240);
  for (const cv::Rect& r : {hole, strip}) bgra(r).setTo(cv::Scalar(0, 0, 0, 0));
  const std::string path = test::TempDir("signal-nodata") + "/scene.png";
  ASSERT_TRUE(cv::imwrite(path, bgra));
  const Image image = LoadImage(path);
  ASSERT_FALSE(image.valid.empty());
  ASSERT_EQ(cv::countNonZero(image.valid), 320 * 240 - hole.area() - strip.area());
  const int margin = SignalOptions{}.margin;
  for (const Named& e : AllExtractors()) {
    const Features f = e.extractor->Extract(image);
    EXPECT_GT(f.size(), 20u) << e.name;
    int bad = 0;
    for (const auto& p : f.keypoints) {
      const int x = static_cast<int>(std::lround(p.x)), y = static_cast<int>(std::lround(p.y));
      const int to_edge = std::min({x, y, image.width() - 1 - x, image.height() - 1 - y});
      bad += DistanceTo(p, hole) <= margin || DistanceTo(p, strip) <= margin || to_edge < margin;
    }
    EXPECT_EQ(bad, 0) << e.name << ": " << bad << " of " << f.size() << " keypoints on nodata or near an edge";
    // The fill's edge is a strong step: without the mask keypoints crowd along it.
    int unmasked_bad = 0;
    for (const auto& p : UnmaskedKeypoints(e, image)) unmasked_bad += DistanceTo(p, hole) <= margin;
    std::cout << "  " << e.name << ": " << f.size() << " keypoints; without the mask " << unmasked_bad
              << " on or beside the hole\n";
  }
}

// A GeoTIFF nodata value on the network's resized input: the mask follows the resize.
TEST(SignalKeypoints, NodataOfAResizedNetworkInputIsHonoured) {
  const std::string weights = DefaultModelPath("fastmapglue");
  if (weights.empty()) GTEST_SKIP() << "weights/fastmapglue.safetensors is not installed; skipped";
  cv::Mat big;
  cv::resize(SceneRgb(), big, {640, 480}, 0, 0, cv::INTER_LINEAR);
  Image image = ImageFromRgb(big);
  const cv::Rect hole(300, 100, 200, 200);
  image.valid = cv::Mat(image.size(), CV_8UC1, cv::Scalar(255));
  image.valid(hole).setTo(0);
  const SafeTensors file = ReadSafetensors(weights);
  SuperPointOptions o;
  o.keypoints = ReadModelConfig(file).keypoints;
  o.prefix = SuperPointPrefix(file);
  o.max_side = 320;  // the network sees half the pixels: the margin is 8 px of the image
  const Features f = SuperPointExtractor(o, file).Extract(image);
  EXPECT_GT(f.size(), 50u);
  for (const auto& p : f.keypoints) EXPECT_GT(DistanceTo(p, hole), 2 * SignalOptions{}.margin - 2) << p;
}

// The share of a method's unmasked keypoints that the mask keeps on `image`.
double KeptShare(const Named& e, const Image& image, const SignalOptions& o = {}) {
  const std::vector<cv::Point2f> points = UnmaskedKeypoints(e, image);
  if (points.empty()) return 1.0;
  return static_cast<double>(OnSignalIndices(SignalMask(image, o), points).size()) / points.size();
}

TEST(SignalKeypoints, RealImageKeepsNearlyAllItsKeypoints) {
  MAPGLUE_REQUIRE_SHARED(path, "srif/Optical-Map/pair1_1.jpg");
  const Image image = LoadImage(path);
  for (const Named& e : AllExtractors()) {
    const double kept = KeptShare(e, image);
    std::cout << "  " << e.name << ": " << 100 * kept << " % of the keypoints kept\n";
    EXPECT_GE(kept, 0.9) << e.name;
    // The budget goes to the pixels with signal: at least the kept ones are still there.
    const double unmasked = static_cast<double>(UnmaskedKeypoints(e, image).size());
    EXPECT_GE(static_cast<double>(e.extractor->Extract(image).size()), 0.98 * kept * unmasked) << e.name;
  }
}

// Maps have flat fills, whose insides legitimately get no keypoints: what the contrast floor
// alone removes on SRIF Optical-Map maps (printed for the report), and a guard that it stays small.
TEST(SignalKeypoints, ContrastFloorRemovesFewKeypointsOnMaps) {
  MAPGLUE_REQUIRE_SHARED(dir, "srif/Optical-Map");
  SignalOptions floor_only;
  floor_only.margin = 0;
  const std::vector<Named> extractors = AllExtractors();
  std::vector<double> removed(extractors.size(), 0);
  int images = 0;
  for (const int pair : {1, 7, 30, 60, 90, 121, 140}) {
    const std::string path = dir + "/pair" + std::to_string(pair) + "_2.jpg";
    const Image image = LoadImage(path);
    ++images;
    std::cout << "  pair" << pair << "_2:";
    for (size_t i = 0; i < extractors.size(); ++i) {
      const double lost = 1.0 - KeptShare(extractors[i], image, floor_only);
      removed[i] += lost;
      std::printf(" %s %.1f %%", extractors[i].name.c_str(), 100 * lost);
    }
    std::cout << "\n";
  }
  for (size_t i = 0; i < extractors.size(); ++i) {
    const double mean = removed[i] / images;
    std::printf("  %s: the floor removes %.1f %% of the keypoints on average\n", extractors[i].name.c_str(), 100 * mean);
    // Measured 0.2 % (SIFT), 0 (ORB, AKAZE), 7.4 % (the shipped SES: its 8 px lattice covers the fills).
    if (extractors[i].name.rfind("random", 0) != 0) {
      EXPECT_LT(mean, 0.1) << extractors[i].name;
    }
  }
}

}  // namespace
}  // namespace mapglue
