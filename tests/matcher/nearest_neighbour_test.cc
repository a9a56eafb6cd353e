#include "mapglue/matcher/nearest_neighbour.h"

#include <gtest/gtest.h>

namespace mapglue {
namespace {

Features FromRows(const std::vector<std::vector<float>>& rows) {
  Features f;
  f.descriptors = cv::Mat(static_cast<int>(rows.size()), static_cast<int>(rows[0].size()), CV_32F);
  for (size_t i = 0; i < rows.size(); ++i) {
    for (size_t j = 0; j < rows[i].size(); ++j) f.descriptors.at<float>(static_cast<int>(i), static_cast<int>(j)) = rows[i][j];
    f.keypoints.emplace_back(static_cast<float>(i), 0.f);
    f.scores.push_back(1);
  }
  return f;
}

TEST(NearestNeighbour, RatioTestAndMutualCheck) {
  // 0 -> 0 is clear; 1 is ambiguous between 1 and 2; 2 and 3 both prefer 3 (only 3 is mutual).
  const Features a = FromRows({{0, 0}, {5, 5}, {10, 0.4f}, {10, 0}});
  const Features b = FromRows({{0, 0.1f}, {5, 5.5f}, {5.2f, 4.6f}, {10, 0.1f}});
  auto ratio = MakeNearestNeighbourMatcher({0.8, false});
  Matches m = ratio->Match(a, b);
  ASSERT_GE(m.size(), 1u);
  EXPECT_EQ(m.indices0[0], 0);
  EXPECT_EQ(m.indices1[0], 0);
  for (size_t i = 0; i < m.size(); ++i) EXPECT_NE(m.indices0[i], 1) << "ambiguous match passed the ratio test";

  auto mutual = MakeNearestNeighbourMatcher({0.0, true});
  m = mutual->Match(a, b);
  int matched_to_3 = 0;
  for (size_t i = 0; i < m.size(); ++i) {
    matched_to_3 += m.indices1[i] == 3;
    EXPECT_GE(m.scores[i], 0.f);
    EXPECT_LE(m.scores[i], 1.f);
  }
  EXPECT_EQ(matched_to_3, 1);
}

TEST(NearestNeighbour, BinaryDescriptorsUseHamming) {
  Features a, b;
  a.descriptors = (cv::Mat_<uchar>(2, 1) << 0b00001111, 0b11110000);
  b.descriptors = (cv::Mat_<uchar>(2, 1) << 0b11110001, 0b00001110);
  a.keypoints = b.keypoints = {{0, 0}, {1, 1}};
  const Matches m = MakeNearestNeighbourMatcher({0.0, true})->Match(a, b);
  ASSERT_EQ(m.size(), 2u);
  EXPECT_EQ(m.indices1[0], 1);
  EXPECT_EQ(m.indices1[1], 0);
}

TEST(NearestNeighbour, EmptyInputGivesNoMatches) {
  Features empty;
  const Features b = FromRows({{1, 2}});
  EXPECT_EQ(MakeNearestNeighbourMatcher({})->Match(empty, b).size(), 0u);
}

}  // namespace
}  // namespace mapglue
