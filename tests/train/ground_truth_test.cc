#include "mapglue/train/ground_truth.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace mapglue {
namespace {

torch::Tensor Points(std::vector<float> xy) {
  const int64_t n = static_cast<int64_t>(xy.size() / 2);
  return torch::tensor(xy).view({n, 2});
}

TEST(GroundTruth, KnownAnswersUnderTranslation) {
  const Homography h = Translation(5, 0);
  // kp0: 0 -> (15,10); 1 -> (55,50); 2 -> (105,100); 3 -> (205,200).
  const torch::Tensor kp0 = Points({10, 10, 50, 50, 100, 100, 200, 200});
  // kp1: 0 exact for kp0[0]; 1 near kp0[0] too (1 px, not the nearest); 2 at 1 px of kp0[1] (positive);
  //      3 at 4.5 px of kp0[2] (ignored band); 4 far from everything.
  const torch::Tensor kp1 = Points({15, 10, 16, 10, 56, 50, 109.5f, 100, 300, 300});
  const cv::Size size(400, 400);
  const GroundTruth gt = ComputeGroundTruth(kp0, kp1, h, size, size);
  ASSERT_EQ(gt.positives.size(0), 2);
  EXPECT_EQ(gt.positives[0][0].item<int64_t>(), 0);
  EXPECT_EQ(gt.positives[0][1].item<int64_t>(), 0);
  EXPECT_EQ(gt.positives[1][0].item<int64_t>(), 1);
  EXPECT_EQ(gt.positives[1][1].item<int64_t>(), 2);
  // Negatives: min distance > 6 px.
  EXPECT_FALSE(gt.negative[0][1].item<bool>());  // 1 px: near but not mutual nearest -> ignored
  EXPECT_FALSE(gt.negative[2][3].item<bool>());  // 4.5 px: ignored band
  EXPECT_TRUE(gt.negative[0][2].item<bool>());
  EXPECT_TRUE(gt.negative[3][4].item<bool>());
  // Unmatched: all candidates beyond 6 px.
  EXPECT_FALSE(gt.unmatched0[0].item<bool>());
  EXPECT_FALSE(gt.unmatched0[2].item<bool>());
  EXPECT_TRUE(gt.unmatched0[3].item<bool>());
  EXPECT_TRUE(gt.unmatched1[4].item<bool>());
  EXPECT_FALSE(gt.unmatched1[3].item<bool>());
  EXPECT_TRUE(gt.covisible0.all().item<bool>());
}

TEST(GroundTruth, BothDirectionsCount) {
  // Scale 2: a 2 px error in image1 is 1 px in image0; 5 px in image1 is 2.5 px in image0 (not positive).
  const Homography h = ResizeTransform(2, 2);
  const torch::Tensor kp0 = Points({20, 20});
  const torch::Tensor p = ProjectPoints(kp0, h);
  const float x = p[0][0].item<float>(), y = p[0][1].item<float>();
  EXPECT_TRUE(ComputeGroundTruth(kp0, Points({x + 2, y}), h, {100, 100}, {200, 200}).positives.size(0) == 1);
  EXPECT_TRUE(ComputeGroundTruth(kp0, Points({x + 5, y}), h, {100, 100}, {200, 200}).positives.size(0) == 0);
}

TEST(GroundTruth, EmptyAndOutside) {
  const GroundTruth gt =
      ComputeGroundTruth(torch::zeros({0, 2}), Points({1, 1}), Homography::eye(), {10, 10}, {10, 10});
  EXPECT_EQ(gt.positives.size(0), 0);
  EXPECT_TRUE(gt.unmatched1[0].item<bool>());
  const GroundTruth out = ComputeGroundTruth(Points({5, 5}), Points({5, 5}), Translation(100, 0), {10, 10}, {10, 10});
  EXPECT_FALSE(out.covisible0[0].item<bool>());
  EXPECT_TRUE(out.unmatched0[0].item<bool>());
}

}  // namespace
}  // namespace mapglue
