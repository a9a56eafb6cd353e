#include "mapglue/train/loss.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <array>
#include <cmath>

#include "mapglue/core/error.h"
#include "mapglue/train/backbone.h"
#include "mapglue/train/losses.h"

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

TEST(DenseDescriptorLoss, KnownAnswersForShiftedMaps) {
  // Descriptors that are one-hot in the cell index: view 1 is view 0 shifted right by two cells, so
  // cell (y, x) of view 0 is cell (y, x + 2) of view 1. (A cell is (8 w - 4.5) / (w - 1) px wide in
  // SuperPoint's sampling formula, 8.7 px for w = 6.)
  const int64_t h = 4, w = 6, dim = h * w;
  const torch::Tensor d0 = torch::eye(dim).view({dim, h, w});
  torch::Tensor d1 = torch::zeros({dim, h, w});
  for (int64_t y = 0; y < h; ++y)
    for (int64_t x = 0; x + 2 < w; ++x) d1[y * w + x][y][x + 2] = 1;
  const cv::Size size(8 * w, 8 * h);
  const cv::Matx33d shift(1, 0, 2 * (8.0 * w - 4.5) / (w - 1), 0, 1, 0, 0, 0, 1);
  // Perfect descriptors: the positive has similarity 1, every negative 0 (exclusion 4 px keeps only
  // the positive out of the negatives). Each query: -log(e^(1/t) / (e^(1/t) + (m - 1))).
  const double t = 0.1;
  const torch::Tensor loss = DenseDescriptorLoss(d0, d1, shift, size, size, t, 4);
  const double m = static_cast<double>(dim);
  const double per_query = -std::log(std::exp(1 / t) / (std::exp(1 / t) + (m - 1)));
  EXPECT_NEAR(loss.item<double>(), per_query, 1e-4);
  // A wrong ground truth (no shift) gives a much larger loss.
  const torch::Tensor wrong = DenseDescriptorLoss(d0, d1, cv::Matx33d::eye(), size, size, t, 4);
  EXPECT_GT(wrong.item<double>(), per_query + 5);
  // Nothing covisible: 0.
  const cv::Matx33d away(1, 0, 1000, 0, 1, 0, 0, 0, 1);
  EXPECT_EQ(DenseDescriptorLoss(d0, d1, away, size, size, t).item<double>(), 0.0);
}

TEST(DenseDescriptorLoss, GradientFlowsToBothMaps) {
  torch::manual_seed(1);
  const torch::Tensor a = torch::randn({8, 5, 5}, torch::requires_grad()),
                      b = torch::randn({8, 5, 5}, torch::requires_grad());
  const torch::Tensor na = torch::nn::functional::normalize(a, torch::nn::functional::NormalizeFuncOptions().dim(0));
  const torch::Tensor nb = torch::nn::functional::normalize(b, torch::nn::functional::NormalizeFuncOptions().dim(0));
  DenseDescriptorLoss(na, nb, cv::Matx33d(1, 0, 3, 0, 1, -2, 0, 0, 1), {40, 40}, {40, 40}, 0.1).backward();
  EXPECT_GT(a.grad().abs().sum().item<double>(), 0);
  EXPECT_GT(b.grad().abs().sum().item<double>(), 0);
}

torch::Tensor UnitRows(const torch::Tensor& x) {
  return torch::nn::functional::normalize(x, torch::nn::functional::NormalizeFuncOptions().dim(1));
}

TEST(SimilarityDistillationLoss, ZeroForTheSameStructureInAnyBasis) {
  torch::manual_seed(4);
  const torch::Tensor teacher = UnitRows(torch::randn({40, 16}));
  EXPECT_LT(SimilarityDistillationLoss(teacher, teacher, 0.1).item<double>(), 1e-6);
  // The same structure in a 64-d space under a random rotation: still 0 (no projection head needed).
  const torch::Tensor q = std::get<0>(torch::linalg_qr(torch::randn({64, 64})));
  const torch::Tensor student = torch::matmul(torch::cat({teacher, torch::zeros({40, 48})}, 1), q);
  EXPECT_LT(SimilarityDistillationLoss(student, teacher, 0.1).item<double>(), 1e-5);
  // Unrelated descriptors: clearly above 0.
  EXPECT_GT(SimilarityDistillationLoss(UnitRows(torch::randn({40, 64})), teacher, 0.1).item<double>(), 0.5);
  EXPECT_EQ(SimilarityDistillationLoss(teacher.slice(0, 0, 1), teacher.slice(0, 0, 1), 0.1).item<double>(), 0.0);
}

TEST(SimilarityDistillationLoss, KnownAnswerAndGradientOnlyToTheStudent) {
  // Three points. Teacher: t0 = t1, t2 orthogonal; student: all orthogonal. Temperature 1.
  // Row 0 of the teacher: softmax over j in {1, 2} of (1, 0) = (e / (e + 1), 1 / (e + 1)); the
  // student's row is (1/2, 1/2). Row 1 alike; row 2: both uniform. KL summed over rows / 3.
  const torch::Tensor teacher = torch::tensor({1.f, 0.f, 1.f, 0.f, 0.f, 1.f}).view({3, 2});
  const torch::Tensor student = torch::eye(3).requires_grad_(true);
  const double e = std::exp(1.0), p = e / (e + 1), r = 1 / (e + 1);
  const double kl_row = p * std::log(p / 0.5) + r * std::log(r / 0.5);
  const torch::Tensor loss = SimilarityDistillationLoss(student, teacher, 1.0);
  EXPECT_NEAR(loss.item<double>(), 2 * kl_row / 3, 1e-6);
  const torch::Tensor t = teacher.clone().requires_grad_(true);
  SimilarityDistillationLoss(student, t, 1.0).backward();
  EXPECT_GT(student.grad().abs().sum().item<double>(), 0);
  EXPECT_FALSE(t.grad().defined());
}

TEST(CellLabels, OneLabelPerCellFromTheNmsSurvivors) {
  torch::Tensor scores = torch::zeros({1, 24, 32});  // 3 x 4 cells
  scores[0][8 + 3][16 + 5] = 0.9;                    // cell (1, 2), offset (dy 3, dx 5): channel 29
  scores[0][8 + 6][16 + 1] = 0.5;                    // the same cell, 4 px away: survives NMS, lower
  scores[0][2][26] = 0.7;                            // cell (0, 3): channel 2 * 8 + 2 = 18
  scores[0][2][27] = 0.8;                            // its neighbour suppresses it: channel 19
  scores[0][20][4] = 0.1;                            // under the threshold: dustbin
  scores[0][17][30] = 0.9;                           // 1 px from the right border: dustbin with border 2
  const torch::Tensor labels = CellLabels(scores, 2, 0.2, 2);
  ASSERT_EQ(labels.sizes(), (c10::IntArrayRef{1, 3, 4}));
  torch::Tensor expected = torch::full({1, 3, 4}, 64, torch::kLong);
  expected[0][1][2] = 29;
  expected[0][0][3] = 19;
  EXPECT_TRUE(torch::equal(labels, expected)) << labels;
  // Without the border, the last peak labels cell (2, 3): channel (17 - 16) * 8 + (30 - 24) = 14.
  EXPECT_EQ(CellLabels(scores, 2, 0.2, 0)[0][2][3].item<int64_t>(), 14);
}

TEST(CrossViewScores, HighOnlyWhereBothViewsFireAtTheSameGroundPoint) {
  const cv::Matx33d shift(1, 0, 5, 0, 1, 3, 0, 0, 1);  // view-1 pixel = view-0 pixel + (5, 3)
  torch::Tensor own = torch::zeros({24, 32}), other = torch::zeros({24, 32});
  own[10][10] = 0.64;  // its counterpart (15, 13) has a view-1 keypoint 1 px away, at (16, 13)
  other[13][16] = 1.0;
  own[18][4] = 0.9;  // no view-1 keypoint near (9, 21)
  const torch::Tensor s = CrossViewScores(own, other, shift, 2);
  EXPECT_NEAR(s[10][10].item<double>(), 0.8, 1e-6);  // sqrt(0.64 * 1)
  EXPECT_EQ(s[18][4].item<double>(), 0);
  // Pixels whose counterpart is outside view 1 (x + 5 > 31 or y + 3 > 23) are -1, the rest >= 0.
  EXPECT_EQ(s[0][27].item<double>(), -1);
  EXPECT_EQ(s[21][0].item<double>(), -1);
  EXPECT_GE(s.slice(0, 0, 21).slice(1, 0, 27).min().item<double>(), 0);
  // Without the tolerance the 1 px offset loses it.
  EXPECT_EQ(CrossViewScores(own, other, shift, 0)[10][10].item<double>(), 0);
}

TEST(RepeatabilityLoss, ZeroDisagreementForHeatmapsThatMoveWithTheGround) {
  // Three peaks on a faint background, at least 17 px inside a 64 x 64 view; view 1 is view 0
  // moved by (5, 3).
  const cv::Matx33d shift(1, 0, 5, 0, 1, 3, 0, 0, 1), identity = cv::Matx33d::eye();
  torch::Tensor heat0 = torch::full({64, 64}, 0.01), heat1 = heat0.clone(), off = heat0.clone();
  for (const auto& [x, y] : {std::pair<int, int>{20, 20}, {40, 30}, {30, 44}}) {
    heat0[y][x] = 0.9;
    heat1[y + 3][x + 5] = 0.9;
    off[y][x + 3] = 0.9;  // the same peaks 3 px off
  }
  const double same = RepeatabilityLoss(heat0, heat0, identity, 16).item<double>();
  // Moved with the ground: the cosine term is 0 as for identical views, and the peakiness is equal.
  EXPECT_NEAR(RepeatabilityLoss(heat0, heat1, shift, 16).item<double>(), same, 1e-5);
  // Peaks that do not follow the ground cost more; a flat pair agrees but is not peaky: exactly 1.
  EXPECT_GT(RepeatabilityLoss(heat0, off, identity, 16).item<double>(), same + 0.1);
  const torch::Tensor flat = torch::full({64, 64}, 0.01);
  EXPECT_NEAR(RepeatabilityLoss(flat, flat, identity, 16).item<double>(), 1.0, 1e-5);
  EXPECT_LT(same, 1.0);
  // The gradient reaches both heatmaps.
  const torch::Tensor a = off.clone().requires_grad_(true), b = heat0.clone().requires_grad_(true);
  RepeatabilityLoss(a, b, identity, 16).backward();
  EXPECT_GT(a.grad().abs().sum().item<double>(), 0);
  EXPECT_GT(b.grad().abs().sum().item<double>(), 0);
  EXPECT_THROW(RepeatabilityLoss(heat0, heat1, shift, 15), Error);
}

// Fine maps of C = 2 channels over 40 x 50 px that are 0 but for a value of 30 at each
// (channel, x, y) of `peaks`.
torch::Tensor PeakMap(const std::vector<std::array<int, 3>>& peaks) {
  torch::Tensor m = torch::zeros({2, 40, 50});
  for (const auto& [c, x, y] : peaks) m[c][y][x] = 30;
  return m;
}

TEST(WindowCorrelation, SoftArgmaxOfTheSimilarityAroundEachKeypoint) {
  const torch::Tensor fine1 = PeakMap({{0, 28, 18}});  // 3 px right of and 2 px above (25, 20)
  const torch::Tensor query = torch::tensor({1.f, 0.f, 1.f, 0.f, 0.f, 1.f}).view({3, 2});
  const torch::Tensor kp1 = torch::tensor({25.f, 20.f, 10.f, 30.f, 25.f, 20.f}).view({3, 2});
  const torch::Tensor at = WindowCorrelation(query, fine1, kp1, 7);
  ASSERT_EQ(at.sizes(), (torch::IntArrayRef{3, 2}));
  EXPECT_NEAR(at[0][0].item<double>(), 3, 1e-4);
  EXPECT_NEAR(at[0][1].item<double>(), -2, 1e-4);
  // No peak in its window, or a query that ignores the channel: flat, the window's centre.
  EXPECT_NEAR(at[1].abs().max().item<double>(), 0, 1e-5);
  EXPECT_NEAR(at[2].abs().max().item<double>(), 0, 1e-5);
  // At the corner the window is cut to the map: the mean of what is left, (3.5, 3.5).
  const torch::Tensor corner = WindowCorrelation(query.slice(0, 0, 1), fine1, torch::zeros({1, 2}), 7);
  EXPECT_NEAR(corner[0][0].item<double>(), 3.5, 1e-5);
  EXPECT_NEAR(corner[0][1].item<double>(), 3.5, 1e-5);
  // FineAt reads integer pixels (rounded, clamped).
  const torch::Tensor read = FineAt(fine1, torch::tensor({28.2f, 17.8f, 99.f, -5.f}).view({2, 2}));
  EXPECT_EQ(read[0][0].item<float>(), 30.f);
  EXPECT_EQ(read[1][0].item<float>(), 0.f);
  EXPECT_EQ(WindowCorrelation(torch::zeros({0, 2}), fine1, torch::zeros({0, 2})).size(0), 0);
  EXPECT_THROW(WindowCorrelation(torch::zeros({1, 3}), fine1, torch::zeros({1, 2})), Error);
  // A fresh head gives C channels at full resolution, and checks its input.
  FineNet head;
  head->InitForTraining();
  const std::vector<torch::Tensor> levels = {torch::rand({1, 64, 35, 44}), torch::rand({1, 64, 17, 22}),
                                             torch::rand({1, 128, 8, 11}), torch::randn({1, 128, 4, 5})};
  const torch::Tensor out = head->forward(levels);
  EXPECT_EQ(out.sizes(), (torch::IntArrayRef{1, FineNetImpl::kChannels, 32, 40}));
  EXPECT_NEAR(out.pow(2).sum(1).mean().item<double>(), 1, 1e-5);
  // A centred head's features are centred over the image before their unit length: what every
  // pixel shares (here the last convolution's bias) does not change them; an uncentred one's it does.
  FineNet centred(true);
  centred->InitForTraining();
  const torch::Tensor before = centred->forward(levels);
  {
    torch::NoGradGuard no_grad;
    centred->convFc->bias.add_(5);
    head->convFc->bias.add_(5);
  }
  EXPECT_TRUE(torch::allclose(centred->forward(levels), before, 1e-4, 1e-5));
  EXPECT_FALSE(torch::allclose(head->forward(levels), out, 1e-2, 1e-2));
  std::vector<torch::Tensor> small = levels;
  small[0] = torch::rand({1, 64, 31, 44});
  EXPECT_THROW(head->forward(small), Error);
}

TEST(FineMatchLoss, KnownMissesAndFeaturesThatFindTheTruthGiveZero) {
  // View 1 is view 0 moved 2 px right: positive (0, 0) joins kp0 (10, 10) and kp1 (13, 10).
  const cv::Matx33d shift(1, 0, 2, 0, 1, 0, 0, 0, 1);
  const torch::Tensor kp0 = torch::tensor({10.f, 10.f}).view({1, 2}), kp1 = torch::tensor({13.f, 10.f}).view({1, 2});
  const torch::Tensor positives = torch::tensor({0, 0}, torch::kInt64).view({1, 2});
  double px = -1;
  // Flat features: no move, misses of 1 px each way.
  const double flat = FineMatchLoss(kp0, kp1, torch::zeros({2, 40, 50}), torch::zeros({2, 40, 50}), positives, shift, &px)
                          .item<double>();
  EXPECT_NEAR(px, 1, 1e-5);
  EXPECT_NEAR(flat, std::sqrt(1.25) - 0.5, 1e-5);
  // Features that mark the same ground points in both views: channel 0 at kp0 and its image
  // (12, 10), channel 1 at kp1 and its preimage (11, 10); each direction finds its truth.
  const double found = FineMatchLoss(kp0, kp1, PeakMap({{0, 10, 10}, {1, 11, 10}}), PeakMap({{0, 12, 10}, {1, 13, 10}}),
                                     positives, shift, &px)
                           .item<double>();
  EXPECT_NEAR(px, 0, 1e-3);
  EXPECT_LT(found, 1e-3);
  // The cross-entropy term: flat features spread each window's 225 pixels evenly (log 225 nats
  // each way); the marking features put all of it on the true pixel.
  const double w = 0.5;
  const double flat_ce =
      FineMatchLoss(kp0, kp1, torch::zeros({2, 40, 50}), torch::zeros({2, 40, 50}), positives, shift, &px, w)
          .item<double>();
  EXPECT_NEAR(flat_ce - flat, w * std::log(225.0), 1e-4);
  const double found_ce = FineMatchLoss(kp0, kp1, PeakMap({{0, 10, 10}, {1, 11, 10}}),
                                        PeakMap({{0, 12, 10}, {1, 13, 10}}), positives, shift, &px, w)
                              .item<double>();
  EXPECT_NEAR(found_ce - found, 0, 1e-4);
  // A truth between pixels (view 1 moved 2.5 px): its weight splits over the two pixels beside
  // it, and against flat features the term is log 225 again.
  const cv::Matx33d half(1, 0, 2.5, 0, 1, 0, 0, 0, 1);
  EXPECT_NEAR(FineMatchLoss(kp0, kp1, torch::zeros({2, 40, 50}), torch::zeros({2, 40, 50}), positives, half, &px, w)
                      .item<double>() -
                  FineMatchLoss(kp0, kp1, torch::zeros({2, 40, 50}), torch::zeros({2, 40, 50}), positives, half, &px)
                      .item<double>(),
              w * std::log(225.0), 1e-4);
  EXPECT_THROW(FineMatchLoss(kp0, kp1, torch::zeros({2, 40, 50}), torch::zeros({2, 40, 50}), positives, half, &px, -1),
               Error);
  // The gradient reaches both maps; no positives gives zero.
  const torch::Tensor f0 = torch::randn({2, 40, 50}, torch::requires_grad()), f1 = torch::randn({2, 40, 50}, torch::requires_grad());
  FineMatchLoss(kp0, kp1, f0, f1, positives, shift, nullptr, w).backward();
  EXPECT_GT(f0.grad().abs().sum().item<double>(), 0);
  EXPECT_GT(f1.grad().abs().sum().item<double>(), 0);
  EXPECT_EQ(FineMatchLoss(kp0, kp1, f0, f1, torch::zeros({0, 2}, torch::kInt64), shift, &px).item<double>(), 0);
}

TEST(CellPositions, EachCellsPixelDistributionWhateverItsDustbin) {
  torch::Tensor logits = torch::zeros({1, 65, 2, 3});
  logits[0][64] = 20;                 // every cell all but sure it has no keypoint
  logits[0][3 * 8 + 5][1][2] = 4;     // cell (1, 2) prefers pixel (dy 3, dx 5)
  const torch::Tensor p = CellPositions(logits);
  ASSERT_EQ(p.sizes(), (c10::IntArrayRef{1, 16, 24}));
  const torch::Tensor per_cell = p.view({1, 2, 8, 3, 8}).sum({2, 4});
  EXPECT_TRUE(torch::allclose(per_cell, torch::ones_like(per_cell), 1e-5, 1e-5)) << per_cell;
  EXPECT_NEAR(p[0][0][0].item<double>(), 1.0 / 64, 1e-6);
  const double e = std::exp(4.0);
  EXPECT_NEAR(p[0][8 + 3][16 + 5].item<double>(), e / (e + 63), 1e-5);
}

TEST(ResetDetectorPositions, KeepsWhichCellsAndFlattensWhereInThem) {
  // A detector collapsed onto pixel (5, 7) of every cell (channel 61 far ahead): after the reset,
  // each cell's pixels are about equally likely, and the cells rank as before.
  torch::manual_seed(5);
  SuperPointNet net;
  torch::NoGradGuard no_grad;
  net->convPb->bias[61].add_(10);
  const torch::Tensor image = torch::rand({1, 1, 64, 96});
  const torch::Tensor before = net->DetectorLogits(net->Encode(image));
  ResetDetectorPositions(*net);
  const torch::Tensor after = net->DetectorLogits(net->Encode(image));
  EXPECT_GT(CellPositions(before).max().item<double>(), 0.99);  // collapsed before
  // The cells' scores (1 - the dustbin's probability, a monotone function of the pixels'
  // logsumexp less the dustbin's logit, compared here so that saturated scores do not tie) keep
  // their order: the same top quarter.
  const auto top = [](const torch::Tensor& logits) {
    const torch::Tensor score = (torch::logsumexp(logits[0].slice(0, 0, 64), 0) - logits[0][64]).flatten();
    const torch::Tensor mask = torch::zeros_like(score, score.options().dtype(torch::kBool));
    return mask.index_fill_(0, score.argsort(0, true).slice(0, 0, score.size(0) / 4), true);
  };
  const torch::Tensor a = top(before), b = top(after);
  EXPECT_GE((a & b).sum().item<double>(), 0.9 * a.sum().item<double>());
  const torch::Tensor within = CellPositions(after);
  EXPECT_LT(within.max().item<double>(), 1.5 / 64);
  EXPECT_GT(within.min().item<double>(), 0.5 / 64);
}

TEST(CrossViewCellLabels, LabelsTheRepeatedKeypointInBothViewsAndIgnoresCellsOutsideTheOther) {
  const cv::Matx33d shift(1, 0, 5, 0, 1, 3, 0, 0, 1);
  torch::Tensor scores = torch::zeros({2, 24, 32});  // view 0, view 1 of one pair: 3 x 4 cells
  scores[0][10][10] = 0.5;                           // cell (1, 1), channel 2 * 8 + 2 = 18
  scores[1][13][15] = 0.5;                           // its counterpart: cell (1, 1), channel 5 * 8 + 7 = 47
  scores[0][4][20] = 0.9;                            // view 0 alone: not a label
  const torch::Tensor labels = CrossViewCellLabels(scores, {shift}, 2, 0.2, 0, 2);
  torch::Tensor expected = torch::full({2, 3, 4}, 64, torch::kLong);
  expected[0][1][1] = 18;
  expected[1][1][1] = 47;
  // View 0's cells whose centre x 28 lands at 33, beyond view 1 (y 20 lands at 23, its last row);
  // view 1's whose centre x 4 comes from x -1 of view 0.
  expected.select(0, 0).select(1, 3).fill_(kIgnoredCell);
  expected.select(0, 1).select(1, 0).fill_(kIgnoredCell);
  EXPECT_TRUE(torch::equal(labels, expected)) << labels;
  // Per view, CellLabels would label view 0's lone keypoint too (cell (0, 2), channel 4 * 8 + 4 = 36).
  EXPECT_EQ(CellLabels(scores, 2, 0.2, 0)[0][0][2].item<int64_t>(), 36);
}

TEST(TeacherDetectorLoss, IgnoredCellsCountForNothing) {
  torch::manual_seed(3);
  const torch::Tensor logits = torch::randn({2, 65, 3, 4});
  torch::Tensor labels = torch::randint(0, 65, {2, 3, 4}, torch::kLong);
  const double all = TeacherDetectorLoss(logits, labels).item<double>();
  // The mean over the kept cells of each view: ignoring view 0's first row changes only view 0's term.
  torch::Tensor some = labels.clone();
  some.select(0, 0).select(0, 0).fill_(kIgnoredCell);
  namespace F = torch::nn::functional;
  const torch::Tensor ce = F::cross_entropy(logits, labels, F::CrossEntropyFuncOptions().reduction(torch::kNone));
  const double view0 = ce[0].slice(0, 1, 3).mean().item<double>(), view1 = ce[1].mean().item<double>();
  EXPECT_NEAR(TeacherDetectorLoss(logits, some).item<double>(), (view0 + view1) / 2, 1e-5);
  EXPECT_NEAR(all, (ce[0].mean().item<double>() + view1) / 2, 1e-5);
  // The trainer's positions-only form: the 64 pixel logits, dustbin labels ignored, is the mean
  // cross-entropy of each view's labelled cells over their pixels alone.
  torch::Tensor positions = labels.clone();
  positions[0][0][0] = 64, positions[1][2][3] = 64;
  positions.masked_fill_(positions == 64, kIgnoredCell);
  const torch::Tensor pixels = logits.slice(1, 0, 64);
  const torch::Tensor ce64 = F::cross_entropy(
      pixels, positions.clamp_min(0), F::CrossEntropyFuncOptions().reduction(torch::kNone));
  const torch::Tensor kept = (positions != kIgnoredCell).to(torch::kFloat);
  const double p0 = ((ce64[0] * kept[0]).sum() / kept[0].sum()).item<double>(),
               p1 = ((ce64[1] * kept[1]).sum() / kept[1].sum()).item<double>();
  EXPECT_NEAR(TeacherDetectorLoss(pixels, positions).item<double>(), (p0 + p1) / 2, 1e-5);
}

TEST(ConfidenceLoss, BinaryCrossEntropyAgainstWhetherTheLayerAlreadyHasTheLastMatches) {
  // Two points per image. The last layer matches 0-0 and 1-1; the first matches 0-0 but 1 to
  // nothing (its row 1 and column 1 peak elsewhere), so points 0 of both images are settled
  // (target 1) and points 1 are not (target 0). Padding (a third column) is ignored.
  const float hi = 0, lo = -5;
  const torch::Tensor last = torch::tensor({hi, lo, -50.f, lo, hi, -50.f}).view({1, 2, 3});
  const torch::Tensor first = torch::tensor({hi, lo, -50.f, hi, lo, -50.f}).view({1, 2, 3});
  const torch::Tensor c0 = torch::tensor({0.9f, 0.3f, 0.5f}).view({1, 3});
  const torch::Tensor c1 = torch::tensor({0.8f, 0.6f, 0.5f}).view({1, 3});
  const torch::Tensor loss = ConfidenceLoss({first, last}, {c0}, {c1}, 0, 2, 2, 0.0);
  const double expected = -(std::log(0.9) + std::log(1 - 0.3) + std::log(0.8) + std::log(1 - 0.6)) / 4;
  EXPECT_NEAR(loss.item<double>(), expected, 1e-5);
  // Confidences that are right lower it; a layer that already agrees everywhere wants 1s.
  const torch::Tensor sure0 = torch::tensor({0.99f, 0.01f, 0.5f}).view({1, 3});
  const torch::Tensor sure1 = torch::tensor({0.99f, 0.01f, 0.5f}).view({1, 3});
  EXPECT_LT(ConfidenceLoss({first, last}, {sure0}, {sure1}, 0, 2, 2, 0.0).item<double>(), 0.02);
  EXPECT_GT(ConfidenceLoss({last, last}, {sure0}, {sure1}, 0, 2, 2, 0.0).item<double>(), 2.0);
  EXPECT_THROW(ConfidenceLoss({first, last}, {}, {}, 0, 2, 2, 0.0), Error);
}

}  // namespace
}  // namespace mapglue
