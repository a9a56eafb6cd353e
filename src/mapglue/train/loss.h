// The matching loss of the paper (Eq. 13-14) on the dual-softmax probabilities P.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <vector>
#include <opencv2/core.hpp>

#include "mapglue/features/superpoint.h"

namespace mapglue {

struct LossOptions {
  double match_threshold = 0.1;  // tau: a predicted match is a mutual argmax of P with p > tau
  double clamp = 1e-6;  // log(1 - p) uses p <= 1 - clamp; log p is taken from log P, floored at 8 log(clamp)
  void Check() const;
};

// The four terms and their set sizes. Every term is a mean over its own set, 0 when the set is empty.
struct LossTerms {
  torch::Tensor total, pos, neg, fp, fn;  // scalars
  int64_t n_pos = 0, n_neg = 0, n_fp = 0, n_fn = 0;
};

// One image pair. log_p: [M, N] log P of Eq. 12 (no padding: slice padded batches first);
// positives: [P, 2] int64 (i, j) GT-positive pairs; negative: [M, N] bool GT negatives (6 px rule).
// The sets of Eq. 14:
//   P  = the GT-positive pairs;                            L_pos = -1/|P|  sum_P  log p_ij
//   N  = every (i, j) that is a GT negative (all entries);  L_neg = -1/|N|  sum_N  log(1 - p_ij)
//   Pr = the predicted matches: (i, j) with j = argmax_j' P(i, j'), i = argmax_i' P(i', j) and
//        p_ij > tau (computed without gradient);
//   FP = Pr intersected with N (predicted, but a GT negative); L_fp = -1/|FP| sum_FP log(1 - p_ij)
//   FN = P minus Pr (GT positive, not predicted);           L_fn = -1/|FN| sum_FN log p_ij
// Pairs in the ignored band (neither positive nor negative) enter only through the softmax.
// L = L_pos + (L_neg + L_fp + L_fn) / 3  (Eq. 13).
LossTerms MatchingLoss(const torch::Tensor& log_p, const torch::Tensor& positives, const torch::Tensor& negative,
                       const LossOptions& options = {});

// Dense descriptor loss (an auxiliary for training SuperPoint from scratch, not in the paper): every
// descriptor cell of one view whose centre (about pixel 8 c + 3.5) lands inside the other view under the
// ground truth is a query; its positive is the other view's descriptor map sampled bilinearly at
// the projected point, its negatives every cell of the other view whose centre is over
// `exclusion_px` from that point. InfoNCE, -log softmax of the positive among them at
// `temperature`, averaged over the queries of both directions (0 with none).
// d0, d1: [D, h, w] L2-normalised maps of views of `size`; h_1_from_0 maps view-0 pixels to view 1.
torch::Tensor DenseDescriptorLoss(const torch::Tensor& d0, const torch::Tensor& d1, const cv::Matx33d& h_1_from_0,
                                  const cv::Size& size0, const cv::Size& size1, double temperature,
                                  double exclusion_px = 8);

// Relational distillation of descriptors (for the warm start from a teacher, not in the paper): row i
// of the student's similarity structure, log q_i = log_softmax_{j != i}(<s_i, s_j> / temperature),
// is pulled towards the teacher's, p_i = softmax_{j != i}(<t_i, t_j> / temperature), by
// KL(p_i || q_i), averaged over the rows. It compares similarities only, so the two descriptor
// spaces may differ in dimension and by any rotation (no projection head is needed); 0 exactly
// when every row of the student's similarities equals the teacher's up to a constant.
// student: [N, D], teacher: [N, Dt], both rows L2-normalised, row k of both at the same point; the
// teacher is taken without gradient. N < 2 gives 0.
torch::Tensor SimilarityDistillationLoss(const torch::Tensor& student, const torch::Tensor& teacher,
                                         double temperature);

// Detector targets from a dense teacher score map, SuperPoint style: [B, H/8, W/8] int64, per 8 x 8
// cell the channel (dy * 8 + dx, as SuperPoint's 65-way softmax orders them) of its highest pixel
// among the survivors of SimpleNms(`nms_radius`) that score above `threshold` and lie at least
// `border` px inside the image, 64 (the dustbin) for a cell with none. scores: [B, H, W] (rows and
// columns beyond a multiple of 8 are ignored).
torch::Tensor CellLabels(const torch::Tensor& scores, int nms_radius, double threshold, int border);

// Where each pixel of a view `own` ([own_h, own_w]) lies in the view `other` ([other_h, other_w])
// by h_other_from_own: grid [1, own_h, own_w, 2] for grid_sample (align_corners: -1 and 1 are the
// centres of the first and last pixel; points at infinity are clamped to stay finite) and inside
// [own_h, own_w] bool, whether the point falls in the other view.
struct ViewWarp {
  torch::Tensor grid, inside;
};
ViewWarp WarpGrid(const cv::Matx33d& h_other_from_own, int64_t own_h, int64_t own_w, int64_t other_h, int64_t other_w,
                  const torch::TensorOptions& options);

// R2D2's repeatability loss (Revaud et al. 2019; not in the paper, issue 13), for a detector that
// fires at the same ground in both views whatever the modality: per direction, 1 - the mean over
// `patch` x `patch` windows (stride patch / 2) wholly inside the other view of the cosine
// similarity between one view's heatmap and the other's warped into it by the ground truth; plus
// its peakiness term, 1 - the mean of (max - mean) of each heatmap over (patch + 1)^2 windows, so
// that agreeing is not won by flat maps. heat0 [H0, W0], heat1 [H1, W1]: the detector's full-
// resolution probabilities (with gradient); the mean of both directions plus the mean peakiness.
torch::Tensor RepeatabilityLoss(const torch::Tensor& heat0, const torch::Tensor& heat1, const cv::Matx33d& h_1_from_0,
                                int patch);

// Teacher scores that repeat across a pair (issue 13: per view, ALIKE's keypoints on a map and on
// a photo of the same ground need not be the same places): the geometric mean of the teacher's
// map of one view, `own` [H, W], and the other view's map `other` [H', W'] warped into it by
// `h_other_from_own` (bilinear) and max-pooled over (2 tolerance + 1)^2 px, so it is high only
// where both views' teacher fires within `tolerance` px of the same ground point, and a threshold
// on it reads as one on both maps. Pixels that project outside the other view are -1.
torch::Tensor CrossViewScores(const torch::Tensor& own, const torch::Tensor& other, const cv::Matx33d& h_other_from_own,
                              int tolerance);

// The label of a cell the detector distillation ignores (cross_entropy's ignore_index).
constexpr int64_t kIgnoredCell = -100;

// CellLabels of CrossViewScores for both views of each pair: scores [2B, H, W] (views 0 of the B
// pairs, then views 1), h_1_from_0[i] pair i's homography; a cell whose centre pixel has no
// counterpart in the other view is kIgnoredCell.
torch::Tensor CrossViewCellLabels(const torch::Tensor& scores, const std::vector<cv::Matx33d>& h_1_from_0,
                                  int nms_radius, double threshold, int border, int tolerance);

// FineMatchLoss: the fine matching head's moves at the ground-truth positives. For positive
// (i, j), image0's fine feature at kp0_i against image1's window around kp1_j moves kp1_j by
// WindowCorrelation (features/superpoint.h), which should land on H kp0_i; and the other way,
// image1's feature at kp1_j moves kp0_i towards H^-1 kp1_j. The loss is the mean over positives
// and both directions of the Charbonnier distance sqrt(|r|^2 + eps^2) - eps (eps 0.5 px: about
// |r| for misses of a pixel or more, quadratic below). kp0 [M, 2], kp1 [N, 2] float px at integer
// positions; fine0, fine1: [C, H, W] (with gradient); positives [P, 2] int64 (i, j).
// `distance`, when given, gets the mean |r| (px). cross_entropy_weight > 0 adds that times the
// mean cross-entropy of each window's softmax against the truth's bilinear weights on its four
// nearest pixels: a first-order pull of the probability onto the true pixel, which the
// expectation alone gives only weakly (a broad softmax's expectation is near the centre whatever
// its peak).
torch::Tensor FineMatchLoss(const torch::Tensor& kp0, const torch::Tensor& kp1, const torch::Tensor& fine0,
                            const torch::Tensor& fine1, const torch::Tensor& positives, const cv::Matx33d& h_1_from_0,
                            double* distance = nullptr, double cross_entropy_weight = 0,
                            double temperature = FineNetImpl::kTemperature);

// The predicted-match mask Pr above: [M, N] bool.
torch::Tensor PredictedMatches(const torch::Tensor& log_p, double threshold);

}  // namespace mapglue
