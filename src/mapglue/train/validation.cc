// Validation during training: the current networks exported to a temporary model file and run
// through the benchmark on config.validation's dataset; one row of AUCs appended to val.csv.
#include <torch/torch.h>

#include <filesystem>
#include <sstream>

#include "mapglue/core/timer.h"
#include "mapglue/eval/benchmark.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/matcher/learned_matcher.h"
#include "mapglue/pipeline/model.h"
#include "mapglue/train/trainer_internal.h"

namespace fs = std::filesystem;

namespace mapglue {

using namespace trainer_internal;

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

}  // namespace mapglue
