// The library's entry point (mapglue.h): results in the input images' pixels, the JSON and CSV of
// `mapglue match`, in-memory images of every layout, the model search folders.
#include "mapglue/mapglue.h"

#include <gtest/gtest.h>

#include <sched.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "mapglue/core/runtime.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/geometry/homography.h"
#include "mapglue/pipeline/model.h"
#include "test_util.h"

namespace mapglue {
namespace {

// An aerial render (image0) and the same render shifted by (dx, dy) (image1), at twice the scene size.
struct ShiftedPair {
  cv::Mat rgb0, rgb1;
};
ShiftedPair Shifted(int dx, int dy) {
  SceneOptions so;
  so.seed = 3;
  const SyntheticScene scene = GenerateScene(so);
  cv::Mat big;
  cv::resize(scene.aerial, big, scene.aerial.size() * 2, 0, 0, cv::INTER_LINEAR);
  cv::Mat shifted;
  const cv::Matx23d t(1, 0, dx, 0, 1, dy);
  cv::warpAffine(big, shifted, t, big.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  return {big, shifted};
}

MatchOptions Sift(int max_side) {
  MatchOptions o;
  o.method = "sift";
  o.max_side = max_side;
  return o;
}

TEST(ImageMatcher, ResultsAreInTheInputImagesPixels) {
  const ShiftedPair pair = Shifted(30, -20);
  ImageMatcher matcher(Sift(pair.rgb0.cols / 2));  // matched at half the size
  const MatchResult r = matcher.Match(ImageFromRgb(pair.rgb0, "a"), ImageFromRgb(pair.rgb1, "b"));
  ASSERT_TRUE(r.success) << r.failure;
  EXPECT_EQ(r.matched0.width(), pair.rgb0.cols / 2);
  const cv::Point2d p = Project(r.H, cv::Point2d(400, 300));
  EXPECT_NEAR(p.x, 430, 1.0);
  EXPECT_NEAR(p.y, 280, 1.0);
  ASSERT_EQ(r.points0.size(), r.scores.size());
  ASSERT_EQ(r.points0.size(), r.inliers.size());
  // An inlier is within the RANSAC threshold in the matched (half-size) images: twice that in the
  // inputs' pixels, plus the estimate's own error against the true shift.
  const double tolerance = 2 * Sift(0).ransac.threshold + 1.0;
  int inliers = 0;
  for (size_t i = 0; i < r.points0.size(); ++i) {
    if (!r.inliers[i]) continue;
    ++inliers;
    EXPECT_NEAR(r.points1[i].x - r.points0[i].x, 30, tolerance);
    EXPECT_NEAR(r.points1[i].y - r.points0[i].y, -20, tolerance);
  }
  EXPECT_EQ(inliers, r.num_inliers);
  EXPECT_EQ(r.method, "sift");
  EXPECT_EQ(r.rotations, 1);  // a classical method's default
  EXPECT_EQ(r.source0, "a");
}

// Eight rotations by default for the learned methods (the remaining turn at most 22.5 degrees,
// inside the shipped model's training), none for the classical ones, which are rotation invariant.
TEST(ImageMatcher, LearnedMethodsSearchEightRotationsByDefault) {
  const ShiftedPair pair = Shifted(12, 7);
  for (const auto& [method, rotations] :
       std::vector<std::pair<std::string, int>>{{"fastmapglue", 8}, {"fastmapglue+sift", 8}, {"orb", 1}}) {
    MatchOptions o;
    o.method = method;
    o.model.max_keypoints = 256;
    o.refine = false;
    ImageMatcher matcher(o);
    const MatchResult r = matcher.Match(ImageFromRgb(pair.rgb0, "a"), ImageFromRgb(pair.rgb1, "b"));
    EXPECT_EQ(r.rotations, rotations) << method;
    EXPECT_EQ(ToJson(r)["options"]["rotations"], rotations) << method;
  }
}

TEST(ImageMatcher, ToJsonAndCsvAreMatchsFiles) {
  const ShiftedPair pair = Shifted(12, 7);
  ImageMatcher matcher(Sift(0));
  const MatchResult r = matcher.Match(ImageFromRgb(pair.rgb0, "a"), ImageFromRgb(pair.rgb1, "b"));
  ASSERT_TRUE(r.success) << r.failure;
  const nlohmann::json j = ToJson(r);
  for (const char* key : {"image0", "image1", "method", "success", "H_1_from_0", "keypoints", "matches", "inliers",
                          "residual_px", "verification_score", "rotation", "rematch", "refinement", "point_refinement",
                          "ensemble", "seconds", "options"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_FALSE(j.contains("failure"));
  EXPECT_EQ(j["options"]["max_keypoints"], 2048);
  EXPECT_EQ(j["options"]["rotations"], 1);
  EXPECT_EQ(j["options"]["rematch"], 1);
  // The shift is found at once, beyond the early stop's bar: no re-match pass was needed.
  EXPECT_TRUE(j["rematch"].is_null()) << j["rematch"];
  ASSERT_EQ(j["rotation"]["candidates"].size(), 1u);
  EXPECT_NEAR(j["rotation"]["candidates"][0]["estimate"][0][2].get<double>(), 12, 1.0);
  EXPECT_EQ(j["matches"], r.points0.size());
  EXPECT_DOUBLE_EQ(j["H_1_from_0"][0][2].get<double>(), r.H(0, 2));
  std::istringstream csv(MatchesCsv(r));
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(line, "x0,y0,x1,y1,score,inlier");
  size_t rows = 0;
  while (std::getline(csv, line)) ++rows;
  EXPECT_EQ(rows, r.points0.size());
}

TEST(ImageMatcher, FilesAndImagesInMemoryGiveTheSameResult) {
  const ShiftedPair pair = Shifted(5, 9);
  const std::string dir = test::TempDir("mapglue-files");
  cv::Mat bgr0, bgr1;
  cv::cvtColor(pair.rgb0, bgr0, cv::COLOR_RGB2BGR);
  cv::cvtColor(pair.rgb1, bgr1, cv::COLOR_RGB2BGR);
  cv::imwrite(dir + "/a.png", bgr0);
  cv::imwrite(dir + "/b.png", bgr1);
  ImageMatcher matcher(Sift(300));
  const MatchResult files = matcher.Match(dir + "/a.png", dir + "/b.png");
  const MatchResult memory = matcher.Match(ImageFromMat(bgr0, true), ImageFromMat(bgr1, true));
  ASSERT_TRUE(files.success) << files.failure;
  for (int i = 0; i < 9; ++i) EXPECT_DOUBLE_EQ(files.H.val[i], memory.H.val[i]);
  EXPECT_EQ(files.num_inliers, memory.num_inliers);
  EXPECT_EQ(files.source0, dir + "/a.png");
}

TEST(ImageMatcher, ExtractGivesKeypointsInTheInputPixels) {
  const ShiftedPair pair = Shifted(0, 0);
  ImageMatcher matcher(Sift(pair.rgb0.cols / 4));
  const Features f = matcher.Extract(ImageFromRgb(pair.rgb0));
  ASSERT_GT(f.size(), 20u);
  EXPECT_EQ(f.image_size, pair.rgb0.size());
  float max_x = 0;
  for (const auto& k : f.keypoints) max_x = std::max(max_x, k.x);
  EXPECT_GT(max_x, pair.rgb0.cols / 2);  // beyond the matched image's width
  EXPECT_LT(max_x, pair.rgb0.cols);
}

TEST(ImageMatcher, AFeatureSourceIsAskedOnlyForTheMembersThatRun) {
  // sift+orb on a shifted copy: SIFT (first) reaches the early stop, so ORB is skipped and never
  // asks for its features of image1; without the early stop both ask, once each. Given features
  // give the result that extracting them gives.
  const ShiftedPair pair = Shifted(14, -9);
  const Image image0 = ImageFromRgb(pair.rgb0, "a"), image1 = ImageFromRgb(pair.rgb1, "b");
  MatchOptions o = Sift(400);
  o.method = "sift+orb";
  for (const double stop_nfa : {-300.0, 0.0}) {
    o.stop_nfa = stop_nfa;
    ImageMatcher matcher(o);
    ASSERT_EQ(matcher.num_members(), 2u);
    std::vector<int> asked(2, 0);
    const MatchResult r = matcher.Match(image0, image1, [&](size_t member) {
      ++asked.at(member);
      return matcher.MemberFeatures(image1, member);  // the source may extract with the matcher itself
    });
    ASSERT_TRUE(r.success) << r.failure;
    ASSERT_EQ(r.candidates.size(), 2u);
    EXPECT_EQ(asked[0], 1) << "stop_nfa " << stop_nfa;
    EXPECT_EQ(asked[1], stop_nfa < 0 ? 0 : 1) << "stop_nfa " << stop_nfa;
    EXPECT_EQ(r.candidates[1].skipped, stop_nfa < 0);
    const MatchResult extracted = matcher.Match(image0, image1);
    for (int i = 0; i < 9; ++i) EXPECT_DOUBLE_EQ(r.H.val[i], extracted.H.val[i]);
  }
  // Features of another size are refused, naming the image.
  ImageMatcher matcher(o);
  const Image smaller = ImageFromRgb(pair.rgb1(cv::Rect(0, 0, 300, 200)).clone(), "c");
  EXPECT_THROW(matcher.Match(image0, image1, [&](size_t member) { return matcher.MemberFeatures(smaller, member); }),
               Error);
  EXPECT_NE(matcher.FeatureSignature(0).find("sift["), std::string::npos);
  EXPECT_NE(matcher.FeatureSignature(1).find("orb["), std::string::npos);
}

TEST(ImageMatcher, OptionsAreChecked) {
  MatchOptions o = Sift(100);
  o.max_side = -1;
  EXPECT_THROW(ImageMatcher{o}, Error);
  o = Sift(100);
  o.rotations = 3;
  EXPECT_THROW(ImageMatcher{o}, Error);
  o = Sift(100);
  o.method = "nope";
  EXPECT_THROW(ImageMatcher{o}, Error);
  o = Sift(100);
  o.threads = -2;
  EXPECT_THROW(ImageMatcher{o}, Error);
  o = Sift(100);
  o.rematch = -1;
  EXPECT_THROW(ImageMatcher{o}, Error);
}

// A C++ caller gets the CLI's thread settings without calling InitRuntime; -1 leaves them.
TEST(ImageMatcher, SetsTheProcessThreads) {
  const auto torch_threads = [] {
    for (const auto& [key, value] : RuntimeInfo())
      if (key == "torch threads") return value.substr(0, value.find(' '));
    return std::string("?");
  };
  MatchOptions o = Sift(100);
  o.threads = 1;
  { ImageMatcher one(o); }
  EXPECT_EQ(torch_threads(), "1");
  o.threads = 2;
  { ImageMatcher two(o); }
  EXPECT_EQ(torch_threads(), "2");
  o.threads = -1;
  { ImageMatcher untouched(o); }
  EXPECT_EQ(torch_threads(), "2");
}

// The default thread count follows the CPU affinity (taskset, a container's cpuset), not the
// machine's core count: more OpenMP threads than cores only wait on each other.
TEST(Runtime, TheDefaultThreadsAreTheCoresThisProcessMayRunOn) {
  cpu_set_t all;
  CPU_ZERO(&all);
  ASSERT_EQ(sched_getaffinity(0, sizeof(all), &all), 0);
  EXPECT_EQ(UsableCores(), CPU_COUNT(&all));
  const char* env = std::getenv("MAPGLUE_THREADS");
  const std::string saved = env ? env : "";
  unsetenv("MAPGLUE_THREADS");
  int cores_seen = 0;
  std::thread pinned([&] {
    cpu_set_t one;
    CPU_ZERO(&one);
    for (int cpu = 0; cpu < CPU_SETSIZE; ++cpu)
      if (CPU_ISSET(cpu, &all)) {
        CPU_SET(cpu, &one);
        break;
      }
    ASSERT_EQ(sched_setaffinity(0, sizeof(one), &one), 0);
    cores_seen = UsableCores();
    InitRuntime();
  });
  pinned.join();
  EXPECT_EQ(cores_seen, 1);
  EXPECT_EQ(Threads(), 1);
  if (!saved.empty()) setenv("MAPGLUE_THREADS", saved.c_str(), 1);
  InitRuntime();  // the process's own default again
  EXPECT_EQ(Threads(), saved.empty() ? CPU_COUNT(&all) : std::stoi(saved));
}

TEST(ImageFromMat, ConvertsEveryLayoutLoadImageReads) {
  cv::Mat gray16(20, 30, CV_16UC1);
  cv::randu(gray16, 0, 4096);
  const Image a = ImageFromMat(gray16);
  EXPECT_EQ(a.rgb.type(), CV_8UC3);
  EXPECT_EQ(a.original_size, cv::Size(30, 20));
  cv::Mat rgba(20, 30, CV_8UC4, cv::Scalar(10, 20, 30, 255));
  const cv::Vec3b p = ImageFromMat(rgba).rgb.at<cv::Vec3b>(0, 0);
  EXPECT_EQ(p, cv::Vec3b(10, 20, 30));
  const cv::Vec3b q = ImageFromMat(rgba, true).rgb.at<cv::Vec3b>(0, 0);
  EXPECT_EQ(q, cv::Vec3b(30, 20, 10));
  cv::Mat f(20, 30, CV_32FC3);
  cv::randu(f, 0.0, 1.0);
  EXPECT_EQ(ImageFromMat(f).rgb.type(), CV_8UC3);
  cv::Mat rgb(20, 30, CV_8UC3, cv::Scalar(1, 2, 3));
  EXPECT_NE(ImageFromMat(rgb).rgb.data, rgb.data);  // its own copy
  EXPECT_THROW(ImageFromMat(cv::Mat(5, 5, CV_64FC1)), Error);
  EXPECT_THROW(ImageFromMat(cv::Mat()), Error);
}

TEST(ModelSearchDirs, AFolderAddedIsSearchedFirst) {
  const std::string dir = test::TempDir("mapglue-search");
  std::ofstream(dir + "/some-model.safetensors") << "x";
  EXPECT_EQ(DefaultModelPath("some-model"), "");
  AddModelSearchDir(dir);
  AddModelSearchDir(dir);
  EXPECT_EQ(DefaultModelPath("some-model"), (std::filesystem::path(dir) / "some-model.safetensors").string());
  int count = 0;
  for (const auto& d : ModelSearchDirs()) count += d == dir;
  EXPECT_EQ(count, 1);
}

}  // namespace
}  // namespace mapglue
