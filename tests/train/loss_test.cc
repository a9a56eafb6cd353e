#include "mapglue/train/loss.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

namespace mapglue {
namespace {

TEST(MatchingLoss, KnownSetsGiveKnownValue) {
  // P (3 x 3): predicted matches (mutual argmax, p > 0.1) are (0,0) and (1,2); (2,1) has p = 0.05.
  const torch::Tensor p = torch::tensor({0.7f, 0.1f, 0.2f,  //
                                         0.1f, 0.3f, 0.6f,  //
                                         0.02f, 0.05f, 0.01f})
                              .view({3, 3});
  const torch::Tensor positives = torch::tensor({0, 0, 2, 1}, torch::kLong).view({2, 2});  // (0,0), (2,1)
  torch::Tensor negative = torch::zeros({3, 3}, torch::kBool);
  negative[1][2] = true;  // predicted -> also a false positive
  negative[0][1] = true;
  const LossTerms t = MatchingLoss(p.log(), positives, negative);
  const double pos = -(std::log(0.7) + std::log(0.05)) / 2;
  const double neg = -(std::log(1 - 0.6) + std::log(1 - 0.1)) / 2;
  const double fp = -std::log(1 - 0.6);
  const double fn = -std::log(0.05);  // (2,1) is not predicted
  EXPECT_EQ(t.n_pos, 2);
  EXPECT_EQ(t.n_neg, 2);
  EXPECT_EQ(t.n_fp, 1);
  EXPECT_EQ(t.n_fn, 1);
  EXPECT_NEAR(t.pos.item<double>(), pos, 1e-5);
  EXPECT_NEAR(t.neg.item<double>(), neg, 1e-5);
  EXPECT_NEAR(t.fp.item<double>(), fp, 1e-5);
  EXPECT_NEAR(t.fn.item<double>(), fn, 1e-5);
  EXPECT_NEAR(t.total.item<double>(), pos + (neg + fp + fn) / 3, 1e-5);
}

TEST(MatchingLoss, EmptySetsGiveZeroTermsAndClampKeepsItFinite) {
  const torch::Tensor log_p = torch::full({2, 2}, -std::numeric_limits<float>::infinity());
  const LossTerms empty = MatchingLoss(log_p, torch::zeros({0, 2}, torch::kLong), torch::zeros({2, 2}, torch::kBool));
  EXPECT_EQ(empty.total.item<double>(), 0);
  EXPECT_EQ(empty.n_fp + empty.n_fn + empty.n_pos + empty.n_neg, 0);
  // p = 0 at a positive: log p floored at 8 log(1e-6), so the loss is finite.
  const LossTerms t =
      MatchingLoss(log_p, torch::tensor({0, 0}, torch::kLong).view({1, 2}), torch::zeros({2, 2}, torch::kBool));
  EXPECT_NEAR(t.pos.item<double>(), -8 * std::log(1e-6), 1e-3);
  EXPECT_TRUE(std::isfinite(t.total.item<double>()));
}

TEST(MatchingLoss, GradientFlows) {
  const torch::Tensor logits = torch::randn({4, 5}, torch::requires_grad());
  const torch::Tensor log_p = torch::log_softmax(logits, 0) + torch::log_softmax(logits, 1);
  const LossTerms t =
      MatchingLoss(log_p, torch::tensor({1, 2}, torch::kLong).view({1, 2}), torch::ones({4, 5}, torch::kBool));
  t.total.backward();
  EXPECT_GT(logits.grad().abs().sum().item<double>(), 0);
}

}  // namespace
}  // namespace mapglue
