// The Trainer's construction (networks, optimiser, data), its optimiser step and its loop; the
// losses of a step are in step_losses.cc, validation in validation.cc, the run folder's files in
// run_folder.cc.
#include "mapglue/train/trainer.h"

#include <torch/torch.h>

#include <algorithm>
#include <cinttypes>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/progress.h"
#include "mapglue/core/runtime.h"
#include "mapglue/core/timer.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/pipeline/model.h"
#include "mapglue/train/trainer_internal.h"

namespace fs = std::filesystem;

namespace mapglue {

using namespace trainer_internal;

namespace {

volatile std::sig_atomic_t g_stop = 0;
void OnSignal(int) {
  g_stop = 1;
}

// Thrown inside a step (between its parts, from a gradient hook during backward, or while waiting
// for data) once SIGINT/SIGTERM has arrived: the step is abandoned, nothing is updated.
struct StepInterrupted {};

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

}  // namespace

namespace trainer_internal {

void StopPoint() {
  if (g_stop) throw StepInterrupted();
}

}  // namespace trainer_internal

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

}  // namespace mapglue
