#include "mapglue/train/trainer.h"

#include <torch/torch.h>

#include <algorithm>
#include <atomic>
#include <cinttypes>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/progress.h"
#include "mapglue/core/runtime.h"
#include "mapglue/core/timer.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/eval/benchmark.h"
#include "mapglue/features/superpoint.h"
#include "mapglue/matcher/learned_matcher.h"
#include "mapglue/matcher/mapglue_net.h"
#include "mapglue/train/alike.h"
#include "mapglue/train/backbone.h"
#include "mapglue/train/ground_truth.h"
#include "mapglue/train/losses.h"

namespace fs = std::filesystem;

namespace mapglue {

namespace {

volatile std::sig_atomic_t g_stop = 0;
void OnSignal(int) {
  g_stop = 1;
}

// Thrown inside a step (between its parts, from a gradient hook during backward, or while waiting
// for data) once SIGINT/SIGTERM has arrived: the step is abandoned, nothing is updated.
struct StepInterrupted {};
void StopPoint() {
  if (g_stop) throw StepInterrupted();
}

// SIGINT and SIGTERM set g_stop while this lives; the previous handlers come back after.
class StopSignals {
 public:
  StopSignals() : int_(std::signal(SIGINT, OnSignal)), term_(std::signal(SIGTERM, OnSignal)) { g_stop = 0; }
  ~StopSignals() {
    std::signal(SIGINT, int_);
    std::signal(SIGTERM, term_);
    g_stop = 0;  // a later Step or LossOn (outside Run) is not stopped by this run's signal
  }
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;

 private:
  using Handler = void (*)(int);
  Handler int_, term_;
};

// Reads checkpoint.pt (`path`) into `ar`; a missing file, or one libtorch cannot read (truncated,
// not a checkpoint), is an Error naming it.
void LoadArchive(const std::string& path, torch::serialize::InputArchive* ar, const torch::Device& device) {
  Require(fs::is_regular_file(path), "train: no checkpoint ", path, " to resume from");
  try {
    ar->load_from(path, device);
  } catch (const c10::Error&) {
    Fail(path, ": truncated or corrupt checkpoint (not a checkpoint.pt that mapglue train wrote)");
  }
}

// Reads `key` of a loaded checkpoint into `module` (or the optimiser): a missing or mis-shaped entry
// is an Error naming the file.
template <class Loadable>
void LoadEntry(torch::serialize::InputArchive& ar, const char* key, Loadable& target, const std::string& path) {
  try {
    torch::serialize::InputArchive part;
    ar.read(key, part);
    target.load(part);
  } catch (const c10::Error&) {
    Fail(path, ": truncated or corrupt checkpoint (its '", key, "' does not load into this run's configuration)");
  }
}

int64_t LoadStep(torch::serialize::InputArchive& ar, const std::string& path) {
  try {
    torch::Tensor s;
    ar.read("step", s);
    return s.item<int64_t>();
  } catch (const c10::Error&) {
    Fail(path, ": truncated or corrupt checkpoint (no step)");
  }
}

torch::Tensor ToImageTensor(const cv::Mat& gray) {
  cv::Mat c = gray.isContinuous() ? gray : gray.clone();
  return torch::from_blob(c.data, {1, 1, c.rows, c.cols}, torch::kFloat32).clone();
}

// Keeps the header and the rows whose first field (a step) is <= `step`.
void TruncateCsv(const std::string& path, int64_t step) {
  std::ifstream in(path);
  if (!in) return;
  std::string line, out;
  bool header = true;
  while (std::getline(in, line)) {
    if (header || (!line.empty() && std::stoll(line.substr(0, line.find(','))) <= step)) out += line + "\n";
    header = false;
  }
  in.close();
  WriteTextAtomically(path, out);
}

void AppendLine(const std::string& path, const std::string& header, const std::string& line) {
  const bool fresh = !fs::exists(path);
  std::ofstream out(path, std::ios::app);
  Require(static_cast<bool>(out), "train: cannot write ", path);
  if (fresh) out << header << "\n";
  out << line << "\n";
}

// `fine` (may be null): the fine matching head, exported under fine.
void ExportNets(const SuperPointNetImpl& sp, const MapGlueNetImpl& matcher, const FineNetImpl* fine,
                const ModelConfig& model, const std::string& path, bool half, const std::string& note) {
  SafeTensors file;
  SaveStateDict(sp, &file, "superpoint.", half);
  SaveStateDict(matcher, &file, "matcher.", half);
  if (fine) SaveStateDict(*fine, &file, "fine.", half);
  file.metadata["mapglue_config"] = model.ToJson().dump();
  file.metadata["note"] = note;
  WriteSafetensors(path, file);
}

// The matcher's input for views [0, b) against views [b, 2b) of `views`, each padded to
// `max_keypoints` (valid marks the real ones); image sizes width x height.
MatcherInput PaddedMatcherInput(const ViewKeypoints& views, int64_t b, int64_t max_keypoints, int64_t width,
                                int64_t height, const torch::Device& device) {
  auto pad = [&](int64_t from) {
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

struct Trainer::Impl {
  TrainConfig config;
  std::string dir;
  torch::Device device{torch::kCPU};
  SuperPointNet sp;
  MapGlueNet matcher{nullptr};
  // The fine matching head; part of the run (checkpoints, exports) when `with_fine`: the fine
  // loss is on, or init_weights had one.
  FineNet fine{nullptr};
  bool with_fine = false;
  ALNet teacher{nullptr};                                // frozen, eval mode; null without config.teacher
  std::vector<torch::Tensor> sp_params, matcher_params;  // Adam's param groups 0 and 1
  std::unique_ptr<torch::optim::Adam> adam;
  std::unique_ptr<TrainData> data;
  std::unique_ptr<BatchQueue> queue;
  int64_t step = 0, saved_step = -1;
  bool bf16 = false;  // SuperPoint's convolutions under CPU autocast (config.precision)

  std::string Path(const char* name) const { return (fs::path(dir) / name).string(); }
  const FineNetImpl* ExportedFine() const { return with_fine ? fine.get() : nullptr; }

  // Loss of pairs [begin, end) of `batch`, scaled by (end - begin) / batch_size; stats accumulate
  // sums over pairs.
  torch::Tensor MicroLoss(const TrainBatch& batch, size_t begin, size_t end, StepStats* acc);
  // The matcher on a micro-batch: log P of every supervised layer (the last only without deep
  // supervision) and, with the confidence loss on, every layer's token confidences but the last's.
  struct MatcherRun {
    std::vector<torch::Tensor> log_p, confidence0, confidence1;
  };
  MatcherRun MatcherLayers(const ViewKeypoints& views, int64_t b, int64_t width, int64_t height);
  // The networks of a new run (seeded; config.init), on `device`; the teacher when configured.
  void InitNetworks();
  // Adam over the parameters that learn (config.init: freeze_conv1, trainable), SuperPoint's and
  // the matcher's in two groups.
  void InitOptimizer();
  void LoadCheckpoint(const std::string& path);
  // Whether every parameter that learns is finite (a divergent update is not).
  bool ParametersFinite() const {
    for (const auto* params : {&sp_params, &matcher_params})
      for (const auto& p : *params)
        if (!torch::isfinite(p).all().item<bool>()) return false;
    return true;
  }
};

Trainer::Impl::MatcherRun Trainer::Impl::MatcherLayers(const ViewKeypoints& views, int64_t b, int64_t width,
                                                       int64_t height) {
  const TrainConfig& c = config;
  MatcherInput in = PaddedMatcherInput(views, b, c.keypoints, width, height, device);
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

void Trainer::Impl::LoadCheckpoint(const std::string& path) {
  torch::serialize::InputArchive ar;
  LoadArchive(path, &ar, device);
  LoadEntry(ar, "superpoint", *sp, path);
  LoadEntry(ar, "matcher", *matcher, path);
  LoadEntry(ar, "optimizer", *adam, path);
  // A run that gained the head after its checkpoint (init_weights replaced by a model with one)
  // keeps the loaded head.
  torch::serialize::InputArchive part;
  if (with_fine && ar.try_read("fine", part)) fine->load(part);
  step = LoadStep(ar, path);
  saved_step = step;
}

void Trainer::Impl::InitNetworks() {
  torch::manual_seed(config.seed);
  sp = SuperPointNet();
  // A resumed run overwrites these from its checkpoint.
  sp->InitForTraining();
  fine = FineNet(config.model.fine_centred);
  fine->InitForTraining();
  with_fine = config.loss.fine > 0;
  matcher = MapGlueNet(config.model.matcher);
  bool matcher_loaded = false;
  if (!config.init.weights.empty()) {
    const SafeTensors file = ReadSafetensors(config.init.weights);
    LoadStateDict(*sp, file, SuperPointPrefix(file));
    if (config.init.matcher && file.contains_prefix("matcher.")) {
      LoadStateDict(*matcher, file, "matcher.");
      matcher_loaded = true;
    }
    if (file.contains_prefix("fine.")) {
      LoadStateDict(*fine, file, "fine.");
      with_fine = true;
    }
  }
  if (config.init.reset_detector_positions) ResetDetectorPositions(*sp);
  if (!matcher_loaded && config.init.matcher_init == "identity")
    matcher->InitForTraining(config.loss.descriptor_temperature);
  sp->to(device);
  matcher->to(device);
  fine->to(device);
  bf16 = device.is_cpu() && UsesBFloat16(config.precision, true);
  if (config.teacher.enabled()) {
    teacher = LoadAlike(config.teacher.weights, config.teacher.kind);
    teacher->to(device);
    for (auto& p : teacher->parameters()) p.set_requires_grad(false);
  }
}

void Trainer::Impl::InitOptimizer() {
  // `trainable` (names as in a model file) limits what learns; every prefix must name something.
  std::vector<int> prefix_used(config.init.trainable.size(), 0);
  auto learns = [&](const std::string& name) {
    if (config.init.trainable.empty()) return true;
    bool any = false;
    for (size_t i = 0; i < config.init.trainable.size(); ++i)
      if (name.rfind(config.init.trainable[i], 0) == 0) any = true, ++prefix_used[i];
    return any;
  };
  for (auto& p : sp->named_parameters()) {
    const bool frozen =
        (config.init.freeze_conv1 && p.key().rfind("conv1", 0) == 0) || !learns("superpoint." + p.key());
    p.value().set_requires_grad(!frozen);
    if (!frozen) sp_params.push_back(p.value());
  }
  // The fine head learns only under its loss (so runs without it keep their optimiser state).
  for (auto& p : fine->named_parameters()) {
    const bool frozen = config.loss.fine <= 0 || !learns("fine." + p.key());
    p.value().set_requires_grad(!frozen);
    if (!frozen) sp_params.push_back(p.value());
  }
  for (auto& p : matcher->named_parameters()) {
    const bool frozen = !learns("matcher." + p.key());
    p.value().set_requires_grad(!frozen);
    if (!frozen) matcher_params.push_back(p.value());
  }
  for (size_t i = 0; i < prefix_used.size(); ++i)
    Require(prefix_used[i] > 0, "train: trainable prefix '", config.init.trainable[i],
            "' names no parameter (names look like superpoint.convPa, matcher.transformers.0 or fine.convFa; "
            "fine.* learns only with fine_weight > 0)");
  // Backward checks for a stop signal as each parameter's gradient arrives, so that SIGTERM ends
  // even a long step within a layer's time.
  for (auto* params : {&sp_params, &matcher_params})
    for (auto& p : *params) p.register_hook([](const torch::Tensor&) { StopPoint(); });
  const OptimizerOptions& o = config.optimizer;
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(sp_params, std::make_unique<torch::optim::AdamOptions>(o.lr));
  groups.emplace_back(matcher_params, std::make_unique<torch::optim::AdamOptions>(o.lr * o.matcher_lr_scale));
  adam = std::make_unique<torch::optim::Adam>(std::move(groups), torch::optim::AdamOptions(o.lr));
}

Trainer::Trainer(const TrainConfig& config, const std::string& out_dir, bool resume, const std::string& device)
    : impl_(std::make_unique<Impl>()) {
  Impl& t = *impl_;
  t.dir = out_dir;
  Require(!fs::exists(out_dir) || fs::is_directory(out_dir), "train: ", out_dir,
          " is a file, not a run folder (give a new folder, or a run's to resume)");
  t.device = ParseDevice(device);
  t.config = resume ? ReadRunConfig(out_dir) : config;
  t.config.Check();
  t.InitNetworks();
  t.InitOptimizer();
  t.data = std::make_unique<TrainData>(t.config.data, t.config.seed);
  for (size_t k = 0; k < t.config.data.sources.size(); ++k) {
    const std::vector<cv::Point2d>& shifts = t.data->shifts(k);
    if (shifts.empty()) continue;
    cv::Point2d mean(0, 0);
    for (const auto& v : shifts) mean += v / static_cast<double>(shifts.size());
    std::fprintf(stderr, "train: %s: ground truth of %zu pairs moved by a mean (%.2f, %.2f) px (correct_shift)\n",
                 t.config.data.sources[k].spec.c_str(), shifts.size(), mean.x, mean.y);
  }
  if (resume) {
    t.LoadCheckpoint(t.Path("checkpoint.pt"));
    TruncateCsv(t.Path("log.csv"), t.step);
    TruncateCsv(t.Path("val.csv"), t.step);
  } else {
    fs::create_directories(out_dir);
    Require(!fs::exists(t.Path("checkpoint.pt")), "train: ", out_dir,
            " already holds a run (use --resume, or another --out)");
    WriteTextAtomically(t.Path("config.json"), t.config.ToJson().dump(2) + "\n");
    fs::remove(t.Path("log.csv"));
    fs::remove(t.Path("val.csv"));
  }
}

Trainer::~Trainer() = default;

const TrainConfig& Trainer::config() const {
  return impl_->config;
}
int64_t Trainer::step() const {
  return impl_->step;
}

StepStats Trainer::Step() {
  Impl& t = *impl_;
  const OptimizerOptions& o = t.config.optimizer;
  Stopwatch watch;
  if (!t.queue) t.queue = std::make_unique<BatchQueue>(*t.data, o.batch_size, t.step);
  const TrainBatch batch = t.queue->Next([] { return g_stop != 0; });
  StopPoint();
  t.sp->train();
  t.matcher->train();
  t.adam->zero_grad();
  StepStats s;
  s.lr = o.LearningRate(t.step);
  auto& groups = t.adam->param_groups();
  static_cast<torch::optim::AdamOptions&>(groups.at(0).options()).lr(s.lr);
  static_cast<torch::optim::AdamOptions&>(groups.at(1).options()).lr(s.lr * o.matcher_lr_scale);
  for (size_t begin = 0; begin < batch.size(); begin += o.micro_batch) {
    const size_t end = std::min(batch.size(), begin + static_cast<size_t>(o.micro_batch));
    StopPoint();
    const torch::Tensor loss = t.MicroLoss(batch, begin, end, &s);
    // A loss without a graph (no keypoint left, e.g. after a divergent update) has no gradient.
    if (loss.requires_grad()) loss.backward();
  }
  StopPoint();
  // Each network is clipped on its own: the matcher's gradient, large while it is young, must not
  // set the backbone's clip factor. grad_norm is the norm of both before clipping.
  double squares = 0;
  for (const std::vector<torch::Tensor>* params : {&t.sp_params, &t.matcher_params}) {
    double n = 0;
    if (o.grad_clip > 0) {
      n = torch::nn::utils::clip_grad_norm_(*params, o.grad_clip);  // the norm before clipping
    } else {
      for (const auto& p : *params)
        if (p.grad().defined()) n += p.grad().pow(2).sum().item<double>();
      n = std::sqrt(n);
    }
    squares += n * n;
  }
  const double norm = std::sqrt(squares);
  s.grad_norm = norm;
  const double n = static_cast<double>(batch.size());
  // Every term of the objective (the matcher's may be off): one that is not finite is divergence.
  const double loss =
      (s.loss + s.detector + s.descriptor + s.dense + s.teacher_descriptor + s.teacher_detector + s.confidence +
       s.repeatability + s.fine) /
      n;
  Require(std::isfinite(loss), "train: training diverged at step ", t.step + 1, " (loss ", loss,
          "); the checkpoint of step ", t.saved_step, " is kept: lower lr, or raise warmup_steps or grad_clip");
  if (std::isfinite(norm)) {
    t.adam->step();
  } else {
    std::fprintf(stderr, "\ntrain: step %" PRId64 ": non-finite gradient, update skipped\n", t.step + 1);
  }
  Require(t.ParametersFinite(), "train: training diverged at step ", t.step + 1, " (loss ", loss,
          ", the update made weights infinite or NaN); the checkpoint of step ", t.saved_step,
          " is kept: lower lr, or raise warmup_steps or grad_clip");
  ++t.step;
  s.step = t.step;
  s.loss /= n, s.pos /= n, s.neg /= n, s.fp /= n, s.fn /= n, s.detector /= n, s.descriptor /= n, s.dense /= n,
      s.positives /= n, s.teacher_descriptor /= n, s.teacher_detector /= n, s.confidence /= n, s.repeatability /= n;
  s.fine /= n, s.fine_px /= n;
  s.seconds = watch.seconds();
  // One row of log.csv; the columns of a run are fixed by its configuration.
  std::string header = "step", row = std::to_string(s.step);
  auto column = [&](const char* name, const char* format, double value) {
    char text[48];
    std::snprintf(text, sizeof text, format, value);
    header += std::string(",") + name;
    row += std::string(",") + text;
  };
  for (const auto& [name, value] : {std::pair<const char*, double>{"loss", s.loss},
                                    {"pos", s.pos},
                                    {"neg", s.neg},
                                    {"fp", s.fp},
                                    {"fn", s.fn},
                                    {"detector", s.detector},
                                    {"descriptor", s.descriptor}})
    column(name, "%.6f", value);
  column("positives", "%.1f", s.positives);
  column("grad_norm", "%.4g", s.grad_norm);
  column("seconds", "%.3f", s.seconds);
  column("lr", "%.3g", s.lr);
  column("dense", "%.6f", s.dense);
  if (t.teacher) {
    column("teacher_descriptor", "%.6f", s.teacher_descriptor);
    column("teacher_detector", "%.6f", s.teacher_detector);
  }
  if (t.config.loss.confidence > 0) column("confidence", "%.6f", s.confidence);
  if (t.config.loss.repeatability > 0) column("repeatability", "%.6f", s.repeatability);
  if (t.config.loss.fine > 0) column("fine", "%.6f", s.fine), column("fine_px", "%.4f", s.fine_px);
  AppendLine(t.Path("log.csv"), header, row);
  return s;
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

void Trainer::SaveCheckpoint() {
  Impl& t = *impl_;
  torch::serialize::OutputArchive ar, a_sp, a_m, a_opt;
  t.sp->save(a_sp);
  t.matcher->save(a_m);
  t.adam->save(a_opt);
  ar.write("superpoint", a_sp);
  ar.write("matcher", a_m);
  ar.write("optimizer", a_opt);
  if (t.with_fine) {
    torch::serialize::OutputArchive a_fine;
    t.fine->save(a_fine);
    ar.write("fine", a_fine);
  }
  ar.write("step", torch::tensor(t.step, torch::kLong));
  WriteAtomically(t.Path("checkpoint.pt"), [&](const std::string& tmp) { ar.save_to(tmp); });
  ExportNets(*t.sp, *t.matcher, t.ExportedFine(), t.config.model, t.Path("model.safetensors"), t.config.export_half,
             "trained by mapglue train, step " + std::to_string(t.step));
  t.saved_step = t.step;
}

std::string Trainer::Validate() {
  Impl& t = *impl_;
  const TrainConfig& c = t.config;
  const std::string model = t.Path("val-model.safetensors");
  ExportNets(*t.sp, *t.matcher, t.ExportedFine(), c.model, model, c.export_half,
             "validation, step " + std::to_string(t.step));
  MethodOptions mo;
  mo.weights = model;
  mo.max_keypoints = c.validation.keypoints;
  mo.device = t.device.is_cuda() ? "cuda" : "cpu";
  auto method = MakeLearnedMethod(c.model.name, mo);
  Dataset ds = OpenDataset(c.validation.dataset);
  if (!c.validation.pairs.empty()) ds = SelectPairs(ds, c.validation.pairs);
  EvalOptions eo;
  eo.repeats = c.validation.repeats;
  eo.progress = false;
  eo.interruption_point = StopPoint;  // a stop signal abandons the pass (Run then stops)
  Stopwatch watch;
  EvalReport report;
  try {
    report = RunBenchmark(ds, c.validation.dataset, *method, eo);
  } catch (...) {
    fs::remove(model);
    throw;
  }
  std::ostringstream csv, text;
  csv << t.step;
  text << "val step " << t.step << ":";
  for (const auto& d : report.summary) {
    text << " " << DifficultyName(d.difficulty);
    for (double a : d.auc) csv << "," << a, text << " " << a;
  }
  csv << "," << watch.seconds();
  AppendLine(t.Path("val.csv"),
             "step,easy_auc3,easy_auc5,easy_auc10,normal_auc3,normal_auc5,normal_auc10,hard_auc3,hard_auc5,hard_auc10,"
             "seconds",
             csv.str());
  fs::remove(model);
  return text.str();
}

void Trainer::Run() {
  Impl& t = *impl_;
  const TrainConfig& c = t.config;
  const StopSignals signals;
  Progress progress("train", c.optimizer.steps);
  if (t.step > 0) progress.Advance(t.step);
  Stopwatch watch;
  StepStats s;
  while (t.step < c.optimizer.steps && !g_stop) {
    try {
      s = Step();
    } catch (...) {
      // A stop signal abandons the step (the exception is StepInterrupted, or whatever libtorch made
      // of it in backward); anything else is a real error.
      if (!g_stop) throw;
      break;
    }
    std::string status;
    // Appends one printf-formatted part to the status line.
    const auto add = [&status](const char* format, auto... values) {
      char part[160];
      std::snprintf(part, sizeof part, format, values...);
      status += part;
    };
    add("loss %.3f (pos %.3f neg %.4f fp %.3f fn %.3f) desc %.3f dense %.3f det %.3f %.0f pos/pair %.1f s/step", s.loss,
        s.pos, s.neg, s.fp, s.fn, s.descriptor, s.dense, s.detector, s.positives, s.seconds);
    if (t.teacher) add(" teacher desc %.3f det %.3f", s.teacher_descriptor, s.teacher_detector);
    if (c.loss.confidence > 0) add(" conf %.3f", s.confidence);
    if (c.loss.repeatability > 0) add(" rep %.3f", s.repeatability);
    if (c.loss.fine > 0) add(" fine %.3f (%.2f px)", s.fine, s.fine_px);
    progress.Advance(1, status);
    if (t.step % c.checkpoint_every == 0) SaveCheckpoint();
    if (c.validation.enabled() && t.step % c.validation.every == 0) {
      try {
        std::fprintf(stderr, "\n%s\n", Validate().c_str());
      } catch (...) {
        if (!g_stop) throw;  // as for a step: only a stop signal ends validation quietly
        break;
      }
    }
    if (c.max_seconds > 0 && watch.seconds() > c.max_seconds) break;
  }
  if (t.saved_step != t.step) SaveCheckpoint();
  progress.Finish(g_stop ? "stopped by signal at step " + std::to_string(t.step) + ", checkpoint written" : "done");
}

void ExportCheckpoint(const std::string& run_dir, const std::string& model_path, bool half) {
  const TrainConfig config = ReadRunConfig(run_dir);
  SuperPointNet sp;
  MapGlueNet matcher(config.model.matcher);
  const std::string path = (fs::path(run_dir) / "checkpoint.pt").string();
  torch::serialize::InputArchive ar;
  LoadArchive(path, &ar, torch::kCPU);
  LoadEntry(ar, "superpoint", *sp, path);
  LoadEntry(ar, "matcher", *matcher, path);
  FineNet fine(config.model.fine_centred);
  torch::serialize::InputArchive part;
  const bool with_fine = ar.try_read("fine", part);
  if (with_fine) fine->load(part);
  ExportNets(*sp, *matcher, with_fine ? fine.get() : nullptr, config.model, model_path, half,
             "trained by mapglue train, step " + std::to_string(LoadStep(ar, path)));
}

}  // namespace mapglue
