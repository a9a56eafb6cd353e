// Simulated modalities (train/modality.h) and the simulated pairs of TrainData: each rendering keeps
// the geometry (edges stay where the input has them), really changes the intensities, and a
// simulated training pair's ground truth is exact.
#include "mapglue/train/modality.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <string>
#include <vector>

#include "mapglue/core/config_json.h"
#include "mapglue/core/error.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/io/image.h"
#include "mapglue/train/data.h"
#include "mapglue/train/train_config.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace mapglue {
namespace {

std::vector<Modality> AllKinds() {
  std::vector<Modality> kinds;
  for (int k = 0; k < kModalityCount; ++k) kinds.push_back(static_cast<Modality>(k));
  return kinds;
}

// 256 x 256 RGB: four flat rectangles of distinct colours (white, yellow, navy, dark red), each at
// least 0.3 in luminance from the faintly noisy gray ground, and a 45-degree cyan line in the
// middle. The rectangles' sides are at least 40 px apart and 16 px from the line, so a profile
// 10 px either side of a side sees that side alone.
const std::vector<cv::Rect>& Rectangles() {
  static const std::vector<cv::Rect> r{{32, 32, 80, 56}, {152, 32, 64, 80}, {32, 136, 56, 80}, {128, 160, 88, 56}};
  return r;
}
cv::Mat TestImage(uint64_t seed = 5) {
  cv::Mat img(256, 256, CV_8UC3), noise(img.size(), CV_8UC3);
  img.setTo(cv::Scalar(120, 130, 110));
  cv::RNG(seed).fill(noise, cv::RNG::UNIFORM, 0, 8);
  img += noise;
  const cv::Scalar colours[] = {{245, 245, 245}, {240, 220, 40}, {20, 30, 140}, {120, 10, 10}};
  for (size_t i = 0; i < Rectangles().size(); ++i) cv::rectangle(img, Rectangles()[i], colours[i], cv::FILLED);
  cv::line(img, {104, 104}, {136, 136}, cv::Scalar(40, 220, 230), 3);
  return img;
}

cv::Mat PlainGray(const cv::Mat& rgb) {
  cv::Mat f;
  ImageFromRgb(rgb).Gray().convertTo(f, CV_32F, 1.0 / 255);
  return f;
}

// One edge of `plain` measured in `other`: the axis it is on, how far `other`'s edge lies from it.
struct EdgeOffset {
  bool across_x;  // a vertical edge (offset along x); false: horizontal (offset along y)
  double offset;  // px, signed
};

// Vertical edges of `plain` (CV_32F): runs of at least 20 rows in which the step between columns
// x-1 and x exceeds 0.12 (0.12: an edge of contrast 0.3 that interpolation split over two columns
// still passes; the 3 rows at each end of a run left out: corners). For each, the profile of
// `other` across it, averaged over the run's rows after a slight blur (speckle), locates `other`'s
// edge: the centroid of its absolute differences above twice the noise floor (the differences at
// the window's ends). A centroid, not a maximum: a step, a line (the edge-only rendering) and a
// dark line beside a step (the map) are all centred on the boundary, while a maximum picks one
// side of a line. Edges whose profile is not significant (the rendering gave both sides one value)
// are skipped.
void VerticalEdgeOffsets(const cv::Mat& plain, const cv::Mat& other, const cv::Mat& valid, bool across_x,
                         std::vector<EdgeOffset>* out) {
  const int w = 10, trim = 3;
  cv::Mat smooth;
  cv::GaussianBlur(other, smooth, cv::Size(0, 0), 1.5);
  const auto measure = [&](int x, int y0, int y1) {  // rows [y0, y1)
    std::vector<double> p(2 * w + 1, 0.0), d(2 * w);
    for (int i = 0; i <= 2 * w; ++i) {
      for (int y = y0; y < y1; ++y) p[i] += smooth.at<float>(y, x - w + i);
      p[i] /= y1 - y0;
    }
    for (int i = 0; i < 2 * w; ++i) d[i] = std::abs(p[i + 1] - p[i]);  // at x - w + i + 0.5
    std::vector<double> ends{d[0], d[1], d[2], d[2 * w - 3], d[2 * w - 2], d[2 * w - 1]};
    std::sort(ends.begin(), ends.end());
    const double floor = ends[3], top = *std::max_element(d.begin(), d.end());
    if (top < 0.01 || top < 8 * floor) return;
    double mass = 0, moment = 0;
    for (int i = 0; i < 2 * w; ++i) {
      const double v = std::max(0.0, d[i] - 2 * floor);
      mass += v, moment += v * (i + 1 - w);  // relative to the boundary at x - 0.5
    }
    out->push_back({across_x, moment / mass});
  };
  for (int x = w + 1; x + w < plain.cols; ++x) {
    int start = -1;
    for (int y = 0; y <= plain.rows; ++y) {
      const bool edge = y < plain.rows && valid.at<uint8_t>(y, x - w) && valid.at<uint8_t>(y, x + w) &&
                        std::abs(plain.at<float>(y, x) - plain.at<float>(y, x - 1)) > 0.12;
      if (edge && start < 0) start = y;
      if (!edge && start >= 0) {
        if (y - start - 2 * trim >= 20) measure(x, start + trim, y - trim);
        start = -1;
      }
    }
  }
}

std::vector<EdgeOffset> EdgeOffsets(const cv::Mat& plain, const cv::Mat& other, cv::Mat valid = cv::Mat()) {
  if (valid.empty()) valid = cv::Mat(plain.size(), CV_8U, cv::Scalar(1));
  std::vector<EdgeOffset> out;
  VerticalEdgeOffsets(plain, other, valid, true, &out);
  VerticalEdgeOffsets(plain.t(), other.t(), cv::Mat(valid.t()), false, &out);
  return out;
}

struct OffsetSummary {
  size_t count = 0;
  double worst = 0, mean_x = 0, mean_y = 0;  // worst |offset|; mean signed offset along each axis
};
OffsetSummary Summarise(const std::vector<EdgeOffset>& offsets) {
  OffsetSummary s;
  int nx = 0, ny = 0;
  for (const auto& o : offsets) {
    s.worst = std::max(s.worst, std::abs(o.offset));
    (o.across_x ? s.mean_x : s.mean_y) += o.offset;
    ++(o.across_x ? nx : ny);
  }
  s.count = offsets.size();
  s.mean_x /= std::max(1, nx), s.mean_y /= std::max(1, ny);
  return s;
}

double Ncc(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat r;
  cv::matchTemplate(a, b, r, cv::TM_CCOEFF_NORMED);
  return r.at<float>(0, 0);
}

cv::Mat Shifted(const cv::Mat& f, double dx, double dy) {
  cv::Mat out;
  cv::warpAffine(f, out, cv::Matx23d(1, 0, dx, 0, 1, dy), f.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  return out;
}

TEST(Modality, EveryRenderingKeepsTheEdgesInPlace) {
  const cv::Mat img = TestImage(), plain = PlainGray(img);
  // The measure itself: the plain image finds its own edges at 0, a copy moved by 1 px at 1.
  const OffsetSummary self = Summarise(EdgeOffsets(plain, plain));
  ASSERT_GE(self.count, 16u);
  EXPECT_LT(self.worst, 0.05);
  const OffsetSummary moved = Summarise(EdgeOffsets(plain, Shifted(plain, 1, -1)));
  EXPECT_NEAR(moved.mean_x, 1, 0.1);
  EXPECT_NEAR(moved.mean_y, -1, 0.1);
  for (Modality kind : AllKinds()) {
    std::vector<EdgeOffset> all;
    // Speckle leaves noise in the averaged profiles, and a strong blur merges a map's dark line with
    // the step beside it into one asymmetric ramp, so single edges of those two may read up to 3 px
    // off (measured: 1.5 and 2.5). The mean over the edges on both sides of every rectangle cancels
    // that and reads a shift of the whole rendering: within 0.35 px (measured: 0.18, the edge-only
    // rendering's Canny lines, which lie on one side of a boundary; a half-pixel shift fails).
    // The web map's labels and pins, drawn at random, can fall beside an edge and pull its profile.
    const double tolerance =
        kind == Modality::kSpeckle || kind == Modality::kBlurred || kind == Modality::kWebMap ? 3 : 1.5;
    for (int seed = 0; seed < 12; ++seed) {
      std::mt19937_64 rng(seed);
      const std::vector<EdgeOffset> e = EdgeOffsets(plain, SimulateModality(img, kind, rng));
      EXPECT_LE(Summarise(e).worst, tolerance) << ModalityName(kind) << " seed " << seed;
      all.insert(all.end(), e.begin(), e.end());
    }
    const OffsetSummary s = Summarise(all);
    EXPECT_GE(s.count, 40u) << ModalityName(kind) << ": the rectangles' edges should mostly survive";
    EXPECT_LT(std::abs(s.mean_x), 0.35) << ModalityName(kind);
    EXPECT_LT(std::abs(s.mean_y), 0.35) << ModalityName(kind);
  }
}

TEST(Modality, OutputIsUnitGrayOfTheInputSizeAndAFunctionOfTheRng) {
  const cv::Mat img = TestImage()(cv::Rect(0, 0, 200, 150)).clone();
  cv::Mat gray;
  cv::cvtColor(img, gray, cv::COLOR_RGB2GRAY);
  for (Modality kind : AllKinds()) {
    for (int seed = 0; seed < 4; ++seed) {
      for (const cv::Mat& input : {img, gray}) {
        std::mt19937_64 rng(seed), again(seed), other(seed + 100);
        const cv::Mat a = SimulateModality(input, kind, rng), b = SimulateModality(input, kind, again);
        ASSERT_EQ(a.type(), CV_32FC1) << ModalityName(kind);
        ASSERT_EQ(a.size(), input.size()) << ModalityName(kind);
        EXPECT_TRUE(cv::checkRange(a, true, nullptr, 0.0, 1.0 + 1e-6)) << ModalityName(kind) << " seed " << seed;
        EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0) << ModalityName(kind);
        EXPECT_GT(cv::norm(a, SimulateModality(input, kind, other), cv::NORM_L1), 0) << ModalityName(kind);
      }
    }
  }
  std::mt19937_64 r1(3), r2(3);
  EXPECT_EQ(cv::norm(SimulateModality(img, r1), SimulateModality(img, r2), cv::NORM_INF), 0);
  std::mt19937_64 rng(1);
  EXPECT_THROW(SimulateModality(cv::Mat(), rng), Error);
  EXPECT_THROW(SimulateModality(cv::Mat(8, 8, CV_32FC3, cv::Scalar::all(0.5)), rng), Error);
}

TEST(Modality, TheCurveTurnsBackAndTheChannelMixReordersIntensities) {
  // On a ramp (column x has gray x) the curve rendering is the curve itself: it must turn at least
  // once (a monotonic curve would only relabel the intensities) and span a real range.
  cv::Mat ramp(4, 256, CV_8UC1);
  for (int x = 0; x < 256; ++x) ramp.col(x).setTo(x);
  for (int seed = 0; seed < 20; ++seed) {
    std::mt19937_64 rng(seed);
    const cv::Mat c = SimulateModality(ramp, Modality::kCurve, rng);
    int turns = 0, last = 0;
    for (int x = 1; x < 256; ++x) {
      const float step = c.at<float>(0, x) - c.at<float>(0, x - 1);
      const int sign = step > 1e-4f ? 1 : step < -1e-4f ? -1 : 0;
      if (sign != 0 && last != 0 && sign != last) ++turns;
      if (sign != 0) last = sign;
    }
    double lo, hi;
    cv::minMaxLoc(c, &lo, &hi);
    EXPECT_GE(turns, 1) << "seed " << seed;
    EXPECT_GT(hi - lo, 0.2) << "seed " << seed;
  }
  // The channel mix weighs the bands otherwise than luminance, sometimes inverted: over seeds, the
  // correlation with the plain gray is often low and sometimes strongly negative.
  const cv::Mat img = TestImage(), plain = PlainGray(img);
  int low = 0, inverted = 0;
  for (int seed = 0; seed < 20; ++seed) {
    std::mt19937_64 rng(seed);
    const double ncc = Ncc(SimulateModality(img, Modality::kChannelMix, rng), plain);
    low += ncc < 0.5, inverted += ncc < -0.5;
  }
  EXPECT_GE(low, 8);
  EXPECT_GE(inverted, 2);
}

TEST(Modality, SpeckleMapEdgesAndBlurHaveTheirOwnLook) {
  const cv::Mat img = TestImage();
  const cv::Rect inside(Rectangles()[0].x + 6, Rectangles()[0].y + 6, Rectangles()[0].width - 12,
                        Rectangles()[0].height - 12);  // the white rectangle, away from its edges
  for (int seed = 0; seed < 12; ++seed) {
    std::mt19937_64 rng(seed);
    // Speckle: a flat bright area becomes grainy (multiplicative noise of at most 4 looks).
    const cv::Mat speckle = SimulateModality(img, Modality::kSpeckle, rng);
    cv::Scalar mean, stddev;
    cv::meanStdDev(speckle(inside), mean, stddev);
    EXPECT_GT(stddev[0], 0.04 * mean[0]) << "speckle seed " << seed;
    // Map: a few flat grays (at most 6 clusters and the line colour); each rectangle one of them.
    const cv::Mat map = SimulateModality(img, Modality::kMap, rng);
    const std::set<float> levels(map.begin<float>(), map.end<float>());
    EXPECT_LE(levels.size(), 7u) << "map seed " << seed;
    double lo, hi;
    cv::minMaxLoc(map(inside), &lo, &hi);
    EXPECT_EQ(lo, hi) << "map seed " << seed;
    // Edges only: flat areas are flat, whatever their gray was; the rectangle's border is not.
    const cv::Mat edges = SimulateModality(img, Modality::kEdges, rng);
    cv::meanStdDev(edges(inside), mean, stddev);
    EXPECT_LT(stddev[0], 0.05) << "edges seed " << seed;
    const cv::Rect r = Rectangles()[0];
    const double border = cv::mean(edges(cv::Rect(r.x - 1, r.y + 8, 2, r.height - 16)))[0];
    EXPECT_GT(std::abs(border - mean[0]), 0.3) << "edges seed " << seed;
    // Blurred (sigma >= 2): no difference between neighbours above the kernel's central tap,
    // 1 / (2 sqrt(2 pi)) = 0.1995 (values in [0, 1]), whatever the rendering below the blur.
    const cv::Mat blurred = SimulateModality(img, Modality::kBlurred, rng);
    cv::Mat dx = blurred.colRange(1, 256) - blurred.colRange(0, 255),
            dy = blurred.rowRange(1, 256) - blurred.rowRange(0, 255);
    EXPECT_LT(std::max(cv::norm(dx, cv::NORM_INF), cv::norm(dy, cv::NORM_INF)), 0.21) << "blurred seed " << seed;
  }
}

TEST(Modality, TheWebMapFillsEachLandCoverFlatAndPale) {
  // The test image's navy rectangle reads as water, the white and the dark red ones as buildings,
  // the yellow one as bare ground, the greenish ground as vegetation: inside each rectangle (away
  // from its edges) one flat fill holds nearly every pixel (labels and pins may cover a few),
  // water below bare ground, every fill pale, and the classes differ from each other.
  const cv::Mat img = TestImage();
  for (int seed = 0; seed < 12; ++seed) {
    std::mt19937_64 rng(seed);
    const cv::Mat web = SimulateModality(img, Modality::kWebMap, rng);
    std::vector<float> fills;
    for (const cv::Rect& r : Rectangles()) {
      const cv::Mat inside = web(cv::Rect(r.x + 8, r.y + 8, r.width - 16, r.height - 16)).clone();
      std::vector<float> v(inside.begin<float>(), inside.end<float>());
      std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
      const float median = v[v.size() / 2];
      const double share = cv::countNonZero(cv::abs(inside - median) < 1e-6) / static_cast<double>(inside.total());
      EXPECT_GT(share, 0.7) << "seed " << seed << " rectangle " << fills.size();
      EXPECT_GT(median, 0.6) << "seed " << seed << " rectangle " << fills.size();
      fills.push_back(median);
    }
    EXPECT_LT(fills[2], fills[1]) << "seed " << seed << ": water (navy) below bare ground (yellow)";
    EXPECT_NE(fills[0], fills[1]) << "seed " << seed;
  }
}

// The test image as pair files (image0 in opt/, an unrelated noise image as image1 in other/, which
// a simulated sample must not read) and a source spec over them.
std::string SimulatedSource() {
  const std::string dir = test::TempDir("modality_source");
  fs::create_directories(fs::path(dir) / "opt");
  fs::create_directories(fs::path(dir) / "other");
  for (int i = 0; i < 3; ++i) {
    SaveImage((fs::path(dir) / "opt" / ("p" + std::to_string(i) + ".png")).string(), TestImage(i));
    cv::Mat noise(256, 256, CV_8UC3);
    cv::RNG(i).fill(noise, cv::RNG::UNIFORM, 0, 256);
    SaveImage((fs::path(dir) / "other" / ("p" + std::to_string(i) + ".png")).string(), noise);
  }
  return "aligned:" + dir + "/opt," + dir + "/other";
}

DataOptions SimulatedOptions() {
  DataOptions o;
  o.sources = {{SimulatedSource(), 1, "1-3", 1.0}};
  o.size = 160;
  o.view_scale = 1;  // a window of the 256 px image at its own scale: the rectangles stay apart
  o.workers = 1;
  // Axis-aligned views (no rotation or perspective), so the rectangles' sides stay rows and columns
  // that EdgeOffsets can measure; scale and translation keep the ground truth away from the identity.
  o.max_rotation_deg = 0, o.perspective = 0;
  o.min_scale = 0.8, o.max_scale = 1.2, o.max_translation = 0.15;
  o.brightness = o.contrast = o.gamma = o.noise = o.blur_probability = 0;
  return o;
}

TEST(TrainData, SimulatedPairsHaveExactGroundTruth) {
  // View 0 warped by the ground truth lands on view 1: the edges of the plain view (view 0 with
  // swap_probability 0, view 1 with 1) are found in the simulated one where they are, and a ground
  // truth moved by 3 px is seen as 3 px off.
  for (double swap : {0.0, 1.0}) {
    DataOptions o = SimulatedOptions();
    o.swap_probability = swap;
    TrainData data(o, 21);
    std::vector<EdgeOffset> all, wrong;
    for (int step = 0; step < 6; ++step) {
      const TrainSample s = data.MakeSample(step, 0);
      ASSERT_EQ(s.image0.size(), cv::Size(160, 160));
      ASSERT_EQ(s.image1.size(), cv::Size(160, 160));
      EXPECT_EQ(s.name.substr(s.name.size() - 4), "+sim") << s.name;
      EXPECT_GT(cv::norm(cv::Mat(s.H_1_from_0 - Homography::eye()), cv::NORM_INF), 1e-3) << "no augmentation drawn";
      for (int moved = 0; moved < 2; ++moved) {
        const Homography h = moved ? Compose(Translation(3, 0), s.H_1_from_0) : s.H_1_from_0;
        cv::Mat warped, valid;
        cv::warpPerspective(s.image0, warped, cv::Mat(h), s.image1.size());
        cv::warpPerspective(cv::Mat(s.image0.size(), CV_8U, cv::Scalar(1)), valid, cv::Mat(h), s.image1.size(),
                            cv::INTER_NEAREST);
        cv::erode(valid, valid, cv::Mat::ones(5, 5, CV_8U));
        const std::vector<EdgeOffset> e =
            swap == 0 ? EdgeOffsets(warped, s.image1, valid) : EdgeOffsets(s.image1, warped, valid);
        std::vector<EdgeOffset>& into = moved ? wrong : all;
        into.insert(into.end(), e.begin(), e.end());
      }
    }
    const OffsetSummary right = Summarise(all), off = Summarise(wrong);
    ASSERT_GE(right.count, 20u) << "swap " << swap;
    EXPECT_LT(std::abs(right.mean_x), 0.5) << "swap " << swap;
    EXPECT_LT(std::abs(right.mean_y), 0.5) << "swap " << swap;
    // The moved ground truth shifts view 0 right by 3 px: its edges are then 3 px right of view 1's
    // (plain warped) or view 1's 3 px left of the warped simulated view's.
    EXPECT_NEAR(std::abs(off.mean_x), 3, 1) << "swap " << swap;
  }
}

TEST(TrainData, SimulateDrawsByItsProbabilityAndIsDeterministic) {
  DataOptions o = SimulatedOptions();
  o.sources[0].simulate = 0.5;
  TrainData data(o, 4);
  int simulated = 0;
  for (int step = 0; step < 24; ++step) {
    const std::string name = data.MakeSample(step, 1).name;
    simulated += name.size() > 4 && name.substr(name.size() - 4) == "+sim";
  }
  EXPECT_GT(simulated, 4);
  EXPECT_LT(simulated, 20);
  const TrainSample a = data.MakeSample(7, 2), b = data.MakeSample(7, 2);
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(cv::norm(a.image0, b.image0, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(a.image1, b.image1, cv::NORM_INF), 0);
  // simulate = 0 never simulates (and draws nothing for it: the samples of sources without it are
  // those of a build without the option).
  o.sources[0].simulate = 0;
  TrainData plain(o, 4);
  for (int step = 0; step < 8; ++step) EXPECT_EQ(plain.MakeSample(step, 0).name.find("+sim"), std::string::npos);
}

TEST(TrainData, SimulateKeyRoundTripsAndIsChecked) {
  DataSource s;
  s.spec = "aligned:a,b";
  s.simulate = 0.25;
  const nlohmann::json j = ConfigToJson(s);
  ASSERT_TRUE(j.contains("simulate"));
  DataSource back;
  ConfigFromJson(j, "source", &back);
  EXPECT_DOUBLE_EQ(back.simulate, 0.25);
  EXPECT_DOUBLE_EQ(DataSource().simulate, 0);
  for (double bad : {-0.1, 1.5}) {
    const nlohmann::json config{{"data", {{"sources", {{{"spec", "aligned:a,b"}, {"simulate", bad}}}}}}};
    try {
      TrainConfig::FromJson(config);
      ADD_FAILURE() << "simulate " << bad << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("simulate"), std::string::npos) << e.what();
    }
  }
  const nlohmann::json good{{"data", {{"sources", {{{"spec", "aligned:a,b"}, {"simulate", 1}}}}}}};
  EXPECT_DOUBLE_EQ(TrainConfig::FromJson(good).data.sources.at(0).simulate, 1);
}

}  // namespace
}  // namespace mapglue
