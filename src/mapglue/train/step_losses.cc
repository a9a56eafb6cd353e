// The loss of a micro-batch: SuperPoint and the matcher run on both views of each pair, then every
// enabled loss term is assembled, weighted, with its statistics (Trainer::Impl::MicroLoss); and
// the loss of a whole batch without an update (Trainer::LossOn).
#include <torch/torch.h>

#include <algorithm>
#include <tuple>
#include <vector>

#include "mapglue/geometry/homography.h"
#include "mapglue/train/ground_truth.h"
#include "mapglue/train/loss.h"
#include "mapglue/train/losses.h"
#include "mapglue/train/trainer_internal.h"

namespace mapglue {

using namespace trainer_internal;

namespace {

torch::Tensor ToImageTensor(const cv::Mat& gray) {
  cv::Mat c = gray.isContinuous() ? gray : gray.clone();
  return torch::from_blob(c.data, {1, 1, c.rows, c.cols}, torch::kFloat32).clone();
}

// The matcher's input for views [0, b) against views [b, 2b) of `views`, each side padded to
// the most keypoints of its views (valid marks the real ones; the matcher masks the rest, so the
// padding changes no result, only the work); image sizes width x height. Padding to the
// configured cap instead made a step of the repeatable stage 1.9x slower (docs/training.md).
MatcherInput PaddedMatcherInput(const ViewKeypoints& views, int64_t b, int64_t width, int64_t height,
                                const torch::Device& device) {
  auto pad = [&](int64_t from) {
    int64_t max_keypoints = 1;
    for (int64_t k = from; k < from + b; ++k) max_keypoints = std::max(max_keypoints, views.keypoints[k].size(0));
    std::vector<torch::Tensor> kp, de, va;
    for (int64_t k = from; k < from + b; ++k) {
      const torch::Tensor& kps = views.keypoints[k];
      const torch::Tensor& descs = views.descriptors[k];
      const int64_t n = kps.size(0);
      kp.push_back(torch::cat({kps, torch::zeros({max_keypoints - n, 2}, kps.options())}, 0));
      de.push_back(torch::cat({descs, torch::zeros({max_keypoints - n, descs.size(1)}, descs.options())}, 0));
      va.push_back(torch::arange(max_keypoints, torch::TensorOptions().device(device)) < n);
    }
    return std::make_tuple(torch::stack(kp), torch::stack(de), torch::stack(va));
  };
  MatcherInput in;
  std::tie(in.keypoints0, in.descriptors0, in.valid0) = pad(0);
  std::tie(in.keypoints1, in.descriptors1, in.valid1) = pad(b);
  in.image_size0 = torch::tensor({static_cast<float>(width), static_cast<float>(height)}, in.keypoints0.options())
                       .view({1, 2})
                       .expand({b, 2})
                       .contiguous();
  in.image_size1 = in.image_size0;
  return in;
}

}  // namespace

Trainer::Impl::MatcherRun Trainer::Impl::MatcherLayers(const ViewKeypoints& views, int64_t b, int64_t width,
                                                       int64_t height) {
  const TrainConfig& c = config;
  MatcherInput in = PaddedMatcherInput(views, b, width, height, device);
  if (!c.loss.matcher_trains_backbone)
    in.descriptors0 = in.descriptors0.detach(), in.descriptors1 = in.descriptors1.detach();
  MatcherOutput out = matcher->forward(in, c.loss.deep_supervision);
  MatcherRun run;
  if (c.loss.deep_supervision) {
    for (size_t l = 0; l + 1 < out.layer_descriptors.size(); ++l) {
      const auto& [desc0, desc1] = out.layer_descriptors[l];
      run.log_p.push_back(matcher->Head(static_cast<int>(l), desc0, desc1, in.valid0, in.valid1));
      if (c.loss.confidence > 0) {
        auto head = matcher->token_confidence[l]->as<TokenConfidence>();
        run.confidence0.push_back(head->forward(desc0.to(torch::kFloat32)));
        run.confidence1.push_back(head->forward(desc1.to(torch::kFloat32)));
      }
    }
  }
  run.log_p.push_back(out.log_scores);
  return run;
}

torch::Tensor Trainer::Impl::MicroLoss(const TrainBatch& batch, size_t begin, size_t end, StepStats* acc) {
  const TrainConfig& c = config;
  const LossWeights& w = c.loss;
  const int64_t b = static_cast<int64_t>(end - begin);
  std::vector<torch::Tensor> images;
  for (size_t i = begin; i < end; ++i) images.push_back(ToImageTensor(batch[i].image0));
  for (size_t i = begin; i < end; ++i) images.push_back(ToImageTensor(batch[i].image1));
  const torch::Tensor image = torch::cat(images, 0).to(device);  // [2b, 1, S, S]: views 0 then views 1
  const int64_t S = image.size(2), W = image.size(3);
  const BackboneOutput dense = RunBackbone(*sp, image, bf16, w.fine > 0 ? fine.get() : nullptr);
  StopPoint();
  TeacherTargets taught;
  if (teacher) taught = RunTeacher(*teacher, image, bf16);
  const ViewKeypoints views = TrainingKeypoints(dense, image, c.model.keypoints, c.keypoints);
  const std::vector<torch::Tensor>& kps = views.keypoints;
  const bool run_matcher = w.matcher > 0 || w.confidence > 0;
  StopPoint();
  const MatcherRun matched = run_matcher ? MatcherLayers(views, b, W, S) : MatcherRun();
  const std::vector<torch::Tensor>& layer_log_p = matched.log_p;
  StopPoint();

  // The losses of each pair, weighted, summed in this order; detector targets from the ground truth.
  const GroundTruthOptions gto{w.positive_threshold, w.negative_threshold};
  const LossOptions lo{w.match_threshold};
  torch::Tensor match_loss = torch::zeros({}, image.options());
  DetectorLoss detector;
  const cv::Size size(static_cast<int>(W), static_cast<int>(S));
  const torch::Tensor heat = w.repeatability > 0 ? CellPositions(dense.logits) : torch::Tensor();
  for (int64_t i = 0; i < b; ++i) {
    const int64_t m = kps[i].size(0), n = kps[b + i].size(0);
    StopPoint();
    const Homography& h = batch[begin + i].H_1_from_0;
    const GroundTruth gt = ComputeGroundTruth(kps[i].cpu(), kps[b + i].cpu(), h, size, size, gto);
    const torch::Tensor positives = gt.positives.to(device), negative = gt.negative.to(device);
    acc->positives += static_cast<double>(positives.size(0));
    if (w.confidence > 0) {
      const torch::Tensor cl = ConfidenceLoss(layer_log_p, matched.confidence0, matched.confidence1, i, m, n,
                                              c.model.matcher.filter_threshold);
      match_loss = match_loss + w.confidence * cl;
      acc->confidence += cl.item<double>();
    }
    if (w.matcher > 0) {
      LossTerms t;
      const torch::Tensor pair_loss = MatcherLoss(layer_log_p, i, m, n, positives, negative, lo, &t);
      acc->loss += t.total.item<double>(), acc->pos += t.pos.item<double>(), acc->neg += t.neg.item<double>();
      acc->fp += t.fp.item<double>(), acc->fn += t.fn.item<double>();
      match_loss = match_loss + w.matcher * pair_loss / static_cast<double>(layer_log_p.size());
    }
    if (w.descriptor > 0 && m > 0 && n > 0) {
      const LossTerms t = DescriptorLoss(views.descriptors[i], views.descriptors[b + i], w.descriptor_temperature,
                                         positives, negative, lo);
      match_loss = match_loss + w.descriptor * t.total;
      acc->descriptor += t.total.item<double>();
    }
    if (w.dense_descriptor > 0) {
      const torch::Tensor dense_loss =
          DenseDescriptorLoss(dense.descriptors[i], dense.descriptors[b + i], h, size, size, w.descriptor_temperature);
      match_loss = match_loss + w.dense_descriptor * dense_loss;
      acc->dense += dense_loss.item<double>();
    }
    if (teacher && c.teacher.descriptor_weight > 0) {
      const torch::Tensor kd = TeacherDescriptorLoss(dense.descriptors[i], dense.descriptors[b + i], taught.cells[i],
                                                     taught.cells[b + i], c.teacher.max_cells, c.teacher.temperature);
      match_loss = match_loss + c.teacher.descriptor_weight * kd;
      acc->teacher_descriptor += kd.item<double>();
    }
    if (w.fine > 0) {
      double px = 0;
      const torch::Tensor fl = FineMatchLoss(kps[i], kps[b + i], dense.fine[i], dense.fine[b + i], positives, h, &px,
                                             w.fine_cross_entropy, c.model.fine_temperature);
      match_loss = match_loss + w.fine * fl;
      acc->fine += fl.item<double>(), acc->fine_px += px;
    }
    if (w.repeatability > 0) {
      const torch::Tensor rl = RepeatabilityLoss(heat[i], heat[b + i], h, w.repeatability_patch);
      match_loss = match_loss + w.repeatability * rl;
      acc->repeatability += rl.item<double>();
    }
    detector.Add(dense.logits[i], ProjectedInside(kps[b + i], Invert(h), W, S, device), kps[i],
                 (gt.unmatched0 & gt.covisible0).to(device));
    detector.Add(dense.logits[b + i], ProjectedInside(kps[i], h, W, S, device), kps[b + i],
                 (gt.unmatched1 & gt.covisible1).to(device));
  }
  const torch::Tensor det_loss = detector.Loss(image.options());
  acc->detector += det_loss.item<double>() * static_cast<double>(b);
  if (teacher && c.teacher.detector_weight > 0) {
    const int border = c.model.keypoints.remove_borders;
    torch::Tensor labels;
    if (c.teacher.cross_view) {
      std::vector<Homography> h;
      for (size_t i = begin; i < end; ++i) h.push_back(batch[i].H_1_from_0);
      labels = CrossViewCellLabels(taught.scores, h, c.teacher.nms_radius, c.teacher.threshold, border,
                                   c.teacher.cross_view_px);
    } else {
      labels = CellLabels(taught.scores, c.teacher.nms_radius, c.teacher.threshold, border);
    }
    // Positions only: the 64 pixel channels, the teacher's empty cells (the dustbin label) ignored.
    if (c.teacher.positions_only) labels.masked_fill_(labels == 64, kIgnoredCell);
    const torch::Tensor kd =
        TeacherDetectorLoss(c.teacher.positions_only ? dense.logits.slice(1, 0, 64) : dense.logits, labels);
    match_loss = match_loss + c.teacher.detector_weight * kd;
    acc->teacher_detector += kd.item<double>();
  }
  const double scale = 1.0 / static_cast<double>(c.optimizer.batch_size);
  return (match_loss + w.detector * det_loss * static_cast<double>(b)) * scale;
}

double Trainer::LossOn(int64_t step) {
  Impl& t = *impl_;
  torch::NoGradGuard no_grad;
  const TrainBatch batch = t.data->MakeBatch(step, t.config.optimizer.batch_size);
  StepStats s;
  double total = 0;
  for (size_t begin = 0; begin < batch.size(); begin += t.config.optimizer.micro_batch) {
    const size_t end = std::min(batch.size(), begin + static_cast<size_t>(t.config.optimizer.micro_batch));
    total += t.MicroLoss(batch, begin, end, &s).item<double>();
  }
  return total;
}

}  // namespace mapglue
