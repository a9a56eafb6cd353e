#include "mapglue/register/feature_cache.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "mapglue/core/error.h"
#include "test_util.h"

namespace mapglue {
namespace {

namespace fs = std::filesystem;

// Two members' features: real descriptors with semantics, a dense and a fine map, and binary ones.
std::vector<Features> Sample() {
  Features a;
  cv::RNG rng(3);
  for (int i = 0; i < 7; ++i) {
    a.keypoints.emplace_back(rng.uniform(0.f, 100.f), rng.uniform(0.f, 80.f));
    a.scores.push_back(rng.uniform(0.f, 1.f));
  }
  a.descriptors = cv::Mat(7, 16, CV_32F);
  rng.fill(a.descriptors, cv::RNG::NORMAL, 0, 1);
  a.semantic = cv::Mat(7, 4, CV_32F);
  rng.fill(a.semantic, cv::RNG::UNIFORM, -1, 1);
  a.image_size = {100, 80};
  a.cells = {5, 3};
  a.dense = cv::Mat(15, 16, CV_32F);
  rng.fill(a.dense, cv::RNG::NORMAL, 0, 1);
  a.dense_scale = {0.5, 0.25};
  a.fine_size = {6, 4};
  a.fine_temperature = 0.05;
  a.fine = cv::Mat(3, 24, CV_32F);
  rng.fill(a.fine, cv::RNG::NORMAL, 0, 1);
  Features b;
  b.keypoints = {{1, 2}, {3, 4}};
  b.scores = {0.5f, 0.25f};
  b.descriptors = cv::Mat(2, 32, CV_8U);
  rng.fill(b.descriptors, cv::RNG::UNIFORM, 0, 256);
  b.image_size = {100, 80};
  return {a, b};
}

bool Same(const Features& x, const Features& y) {
  return x.keypoints == y.keypoints && x.scores == y.scores && x.image_size == y.image_size &&
         x.descriptors.type() == y.descriptors.type() && x.descriptors.size() == y.descriptors.size() &&
         cv::norm(x.descriptors, y.descriptors, cv::NORM_INF) == 0 && x.semantic.size() == y.semantic.size() &&
         (x.semantic.empty() || cv::norm(x.semantic, y.semantic, cv::NORM_INF) == 0) && x.cells == y.cells &&
         x.dense_scale == y.dense_scale && x.dense.size() == y.dense.size() &&
         (x.dense.empty() || cv::norm(x.dense, y.dense, cv::NORM_INF) == 0) && x.fine_size == y.fine_size &&
         x.fine_temperature == y.fine_temperature &&
         x.fine.size() == y.fine.size() && (x.fine.empty() || cv::norm(x.fine, y.fine, cv::NORM_INF) == 0);
}

TEST(FeatureCache, AnEntryReadsBackExactlyAndABadOneSaysWhy) {
  const auto f = Sample();
  const std::string bytes = FeatureEntryBytes("key-1", f);
  std::vector<Features> back;
  std::string why;
  ASSERT_TRUE(ParseFeatureEntry(bytes, "key-1", &back, &why)) << why;
  ASSERT_EQ(back.size(), 2u);
  EXPECT_TRUE(Same(back[0], f[0]));
  EXPECT_TRUE(Same(back[1], f[1]));

  EXPECT_FALSE(ParseFeatureEntry(bytes, "key-2", &back, &why));
  EXPECT_NE(why.find("stale"), std::string::npos) << why;
  EXPECT_FALSE(ParseFeatureEntry(bytes.substr(0, bytes.size() - 9), "key-1", &back, &why));
  EXPECT_NE(why.find("truncated"), std::string::npos) << why;
  std::string flipped = bytes;
  flipped[bytes.size() / 2] = static_cast<char>(flipped[bytes.size() / 2] ^ 1);
  EXPECT_FALSE(ParseFeatureEntry(flipped, "key-1", &back, &why));
  EXPECT_NE(why.find("checksum"), std::string::npos) << why;
  EXPECT_FALSE(ParseFeatureEntry("hello", "key-1", &back, &why));
  EXPECT_FALSE(ParseFeatureEntry("", "key-1", &back, &why));
}

TEST(FeatureCache, ComputesOnceServesFromMemoryAndDiskAndReplacesABadFile) {
  const std::string dir = test::TempDir("feature-cache") + "/c";
  fs::remove_all(dir);
  int calls = 0;
  auto compute = [&] {
    ++calls;
    return Sample();
  };
  {
    FeatureCache cache(dir);
    cache.Get("k", compute);
    cache.Get("k", compute);
    EXPECT_EQ(calls, 1);
    EXPECT_EQ(cache.stats().computed, 1);
    EXPECT_EQ(cache.stats().memory_hits, 1);
    EXPECT_TRUE(fs::exists(cache.PathOf("k")));
  }
  FeatureCache again(dir);
  const auto e = again.Get("k", compute);
  EXPECT_EQ(calls, 1);
  EXPECT_EQ(again.stats().disk_hits, 1);
  EXPECT_TRUE(Same((*e)[0], Sample()[0]));

  std::ofstream(again.PathOf("j"), std::ios::binary) << "garbage";
  std::vector<std::string> warnings;
  FeatureCache third(dir);
  third.Get("j", compute, &warnings);
  EXPECT_EQ(calls, 2);
  EXPECT_EQ(third.stats().rejected, 1);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find(third.PathOf("j")), std::string::npos) << warnings[0];
  std::vector<Features> read;
  std::string why;
  std::ifstream in(third.PathOf("j"), std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_TRUE(ParseFeatureEntry(bytes, "j", &read, &why)) << "rewritten whole: " << why;

  // A memory bound of 0 keeps only the latest entry.
  FeatureCache small("", 0);
  small.Get("a", compute);
  small.Get("b", compute);
  small.Get("a", compute);
  EXPECT_EQ(small.stats().computed, 3);
}

}  // namespace
}  // namespace mapglue
