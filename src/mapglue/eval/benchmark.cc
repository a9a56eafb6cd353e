#include "mapglue/eval/benchmark.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <limits>
#include <optional>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/json_util.h"
#include "mapglue/core/progress.h"
#include "mapglue/core/timer.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/io/image.h"
#include "mapglue/pipeline/pipeline.h"

namespace mapglue {

void EvalOptions::Check() const {
  Require(!difficulties.empty(), "at least one difficulty is needed");
  Require(repeats > 0, "repeats must be > 0, got ", repeats);
  Require(max_side >= 0, "max side must be >= 0 (0 = no resize), got ", max_side);
  Require(!auc_thresholds.empty(), "at least one AUC threshold is needed");
  for (double t : auc_thresholds) Require(t > 0, "AUC thresholds must be > 0, got ", t);
  for (double t : correct_thresholds) Require(t > 0, "correct-match thresholds must be > 0, got ", t);
  Require(rotations == -1 || rotations >= 1, "rotations must be 1, 2, 4, 8 or -1 (per method), got ", rotations);
  Registration(true).Check();
  Registration(false).Check();
}

RegistrationOptions EvalOptions::Registration(bool learned) const {
  RegistrationOptions r;
  r.rotations = rotations != -1 ? rotations : (learned ? 8 : 1);
  CopySearchSettings(*this, &r);
  r.verify = verify;
  r.verify_options = verify_options;
  return r;
}

namespace {

std::string CellFileName(const CellRecord& c) {
  std::string name = c.pair;
  std::replace_if(name.begin(), name.end(), [](char ch) { return ch == '/' || ch == '\\' || ch == ' '; }, '_');
  return name + "_" + DifficultyName(c.difficulty) + "_" + std::to_string(c.repeat) + ".json";
}

void WriteCellMatches(const std::string& dir, const CellRecord& c, const cv::Size& size, const Homography& truth,
                      const EnsembleResult& ensemble) {
  const PairResult& r = ensemble.best;
  nlohmann::json points0 = nlohmann::json::array(), points1 = nlohmann::json::array();
  for (size_t i = 0; i < r.points0.size(); ++i) {
    points0.push_back({r.points0[i].x, r.points0[i].y});
    points1.push_back({r.points1[i].x, r.points1[i].y});
  }
  std::vector<int> inliers(r.homography.inliers.begin(), r.homography.inliers.end());
  nlohmann::json rotations = nlohmann::json::array();
  for (const auto& k : r.rotations) rotations.push_back(ToJson(k));
  nlohmann::json j = {{"pair", c.pair},
                      {"difficulty", DifficultyName(c.difficulty)},
                      {"repeat", c.repeat},
                      {"size", {size.width, size.height}},
                      {"truth", HomographyJson(truth)},
                      {"success", c.success},  // the cell's verdict, the verification's included
                      {"estimate", HomographyJson(r.homography.H)},
                      {"points0", points0},
                      {"points1", points1},
                      {"scores", r.matches.scores},
                      {"inliers", inliers},
                      {"rotations", rotations},
                      {"rematch", ToJson(r.rematch)},
                      {"ensemble", EnsembleJson(ensemble.candidates, ensemble.winner)}};
  if (!c.success) j["failure"] = c.failure;
  WriteTextAtomically((std::filesystem::path(dir) / CellFileName(c)).string(), j.dump() + "\n");
}

// One cell: warp the source, register it against the reference with every method (features of
// the reference cached per method), score the verified best.
CellRecord RunCell(const std::vector<Method*>& methods, const Image& image0, const Image& image1,
                   const std::vector<Features>& features1, double extract1_seconds, const Homography& truth_1_from_0,
                   const ImagePair& pair, Difficulty difficulty, int repeat, const EvalOptions& options) {
  CellRecord c;
  c.pair = pair.name;
  c.difficulty = difficulty;
  c.repeat = repeat;
  c.seed = CellSeed(options.seed, pair.name, difficulty, repeat);
  std::mt19937_64 rng(c.seed);
  const SampledTransform t = SampleTransform(RangesFor(difficulty), image0.size(), rng);
  c.rotation_deg = t.rotation_deg, c.scale = t.scale, c.tx = t.tx, c.ty = t.ty;

  cv::Mat warped;
  cv::warpPerspective(image0.rgb, warped, cv::Mat(t.H), image0.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  const Image source = ImageFromRgb(warped, pair.path0);
  const Homography truth = Normalize(truth_1_from_0 * Invert(t.H));  // image1 from warped image0

  std::vector<EnsembleMember> members;
  for (size_t i = 0; i < methods.size(); ++i) {
    EnsembleMember m;
    m.method = methods[i];
    m.features1 = [&features1, i] { return features1[i]; };
    m.options = options.Registration(IsLearnedMethod(methods[i]->name()));
    m.options.ransac.seed = static_cast<int>(c.seed & 0x7fffffff);
    members.push_back(m);
  }
  Stopwatch watch;
  const EnsembleResult ensemble = RegisterEnsemble(members, source, image1);
  const double register_seconds = watch.seconds();
  PairResult r = ensemble.best;
  if (options.verify) VerifyRegistration(&r, source, image1, options.verify_options);
  c.found_rotation_deg = r.rotation_deg;
  if (methods.size() > 1) c.winner = ensemble.candidates[ensemble.winner].method;
  c.rematch_kept = r.rematch.kept;
  if (r.refined) c.refine_accepted = r.refinement.accepted, c.refine_update_px = r.refinement.update_px;

  c.keypoints0 = static_cast<int>(r.features0.size());
  c.keypoints1 = static_cast<int>(r.features1.size());
  c.matches = static_cast<int>(r.matches.size());
  c.inliers = r.homography.num_inliers;
  const auto errors = ReprojectionErrors(truth, r.points0, r.points1);
  for (double threshold : options.correct_thresholds) c.correct.push_back(CountBelow(errors, threshold));
  c.success = r.homography.success;
  c.failure = r.homography.failure;
  c.error = c.success ? MeanCornerError(r.homography.H, truth, source.size()) : std::numeric_limits<double>::infinity();
  c.seconds = register_seconds + extract1_seconds;
  if (!options.matches_dir.empty()) WriteCellMatches(options.matches_dir, c, source.size(), truth, ensemble);
  return c;
}

DifficultySummary Summarise(Difficulty difficulty, const std::vector<CellRecord>& cells, const EvalOptions& options) {
  DifficultySummary s;
  s.difficulty = difficulty;
  s.correct.assign(options.correct_thresholds.size(), 0.0);
  std::vector<double> errors;
  for (const auto& c : cells) {
    if (c.difficulty != difficulty) continue;
    ++s.cells;
    s.failures += !c.success;
    errors.push_back(c.error);
    for (size_t i = 0; i < c.correct.size(); ++i) s.correct[i] += c.correct[i];
    s.matches += c.matches, s.inliers += c.inliers, s.seconds += c.seconds;
  }
  s.auc = PoseAuc(errors, options.auc_thresholds);
  for (double& a : s.auc) a *= 100.0;
  if (s.cells > 0) {
    for (double& v : s.correct) v /= s.cells;
    s.matches /= s.cells, s.inliers /= s.cells, s.seconds /= s.cells;
  }
  return s;
}

std::string Label(const char* prefix, double threshold) {
  std::ostringstream os;
  os << prefix << threshold;
  return os.str();
}

}  // namespace

EvalReport RunBenchmark(const Dataset& dataset, const std::string& dataset_spec, Method& method,
                        const EvalOptions& options) {
  return RunBenchmark(dataset, dataset_spec, std::vector<Method*>{&method}, options);
}

EvalReport RunBenchmark(const Dataset& dataset, const std::string& dataset_spec, const std::vector<Method*>& methods,
                        const EvalOptions& options) {
  Require(!methods.empty(), "the benchmark needs a method");
  options.Check();
  Require(!dataset.pairs.empty(), dataset_spec, ": no pairs to evaluate");
  const Stopwatch run_watch;
  EvalReport report;
  for (const Method* m : methods) report.method += (report.method.empty() ? "" : "+") + m->name();
  report.dataset = dataset_spec;
  report.pairs = static_cast<int>(dataset.pairs.size());
  report.options = options;

  const int64_t total = static_cast<int64_t>(dataset.pairs.size() * options.difficulties.size() * options.repeats);
  std::optional<Progress> progress;
  if (options.progress) progress.emplace("eval " + report.method, total);
  LoadOptions load;
  load.max_side = options.max_side;
  const auto interruption_point = [&] {
    if (options.interruption_point) options.interruption_point();
  };
  for (const auto& pair : dataset.pairs) {
    interruption_point();
    const Image image0 = LoadImage(pair.path0, load);
    const Image image1 = LoadImage(pair.path1, load);
    // Ground truth between the loaded (possibly resized) images.
    const Homography truth = Normalize(image1.from_original * pair.H_1_from_0 * Invert(image0.from_original));
    // The reference is the same in every cell of this pair: each method extracts it once.
    std::vector<Features> features1(methods.size());
    const double extract1_seconds = TimeSeconds([&] {
      for (size_t i = 0; i < methods.size(); ++i) features1[i] = methods[i]->extractor().Extract(image1);
    });
    for (Difficulty difficulty : options.difficulties) {
      for (int repeat = 0; repeat < options.repeats; ++repeat) {
        interruption_point();
        report.cells.push_back(
            RunCell(methods, image0, image1, features1, extract1_seconds, truth, pair, difficulty, repeat, options));
        if (options.progress) {
          std::ostringstream status;
          status << pair.name << " " << DifficultyName(difficulty) << " err "
                 << std::setprecision(3) << report.cells.back().error;
          progress->Advance(1, status.str());
        }
      }
    }
  }
  if (progress) progress->Finish();
  for (Difficulty d : options.difficulties) report.summary.push_back(Summarise(d, report.cells, options));
  report.wall_seconds = run_watch.seconds();
  return report;
}

CellMatches ReadCellMatches(const std::string& path) {
  const std::vector<char> bytes = ReadFileBytes(path);
  const nlohmann::json j = nlohmann::json::parse(bytes.begin(), bytes.end(), nullptr, false);
  Require(!j.is_discarded() && j.is_object(), path, ": not a JSON object");
  auto matrix = [&](const char* key) {
    Require(j.contains(key), path, ": '", key, "' is missing");
    return HomographyFromJson(j[key], path + ": '" + key + "'");
  };
  auto points = [&](const char* key) {
    Require(j.contains(key) && j[key].is_array(), path, ": '", key, "' must be a list of [x, y]");
    std::vector<cv::Point2f> p;
    for (const auto& xy : j[key]) {
      Require(xy.is_array() && xy.size() == 2, path, ": '", key, "' must be a list of [x, y]");
      p.emplace_back(xy[0].get<float>(), xy[1].get<float>());
    }
    return p;
  };
  CellMatches c;
  try {
    c.pair = j.at("pair").get<std::string>();
    c.difficulty = ParseDifficulty(j.at("difficulty").get<std::string>());
    c.repeat = j.at("repeat").get<int>();
    c.size = cv::Size(j.at("size").at(0).get<int>(), j.at("size").at(1).get<int>());
    c.success = j.at("success").get<bool>();
    c.scores = j.at("scores").get<std::vector<float>>();
    for (int b : j.at("inliers").get<std::vector<int>>()) c.inliers.push_back(b != 0);
  } catch (const nlohmann::json::exception& e) {
    throw Error(path + ": " + e.what());
  }
  c.truth = matrix("truth");
  c.estimate = matrix("estimate");
  c.points0 = points("points0");
  c.points1 = points("points1");
  Require(c.points1.size() == c.points0.size() && c.scores.size() == c.points0.size() &&
              c.inliers.size() == c.points0.size(),
          path, ": points0, points1, scores and inliers must have the same length");
  return c;
}

nlohmann::json RansacJson(const RansacOptions& o) {
  return {{"threshold", o.threshold}, {"max_iterations", o.max_iterations}, {"confidence", o.confidence},
          {"sampler", o.sampler},     {"refit_scale", o.refit_scale},       {"model", o.model}};
}

std::string FormatTables(const std::vector<EvalReport>& reports) {
  std::ostringstream os;
  if (reports.empty()) return "";
  const EvalOptions& o = reports.front().options;
  size_t width = 8;
  for (const auto& r : reports) width = std::max(width, r.method.size() + 2);
  os << std::fixed << std::setprecision(2);

  os << "AUC (%) of the mean corner error, " << reports.front().dataset << ", " << reports.front().pairs
     << " pairs x " << o.repeats << " repeats\n";
  os << std::left << std::setw(static_cast<int>(width)) << "method";
  for (Difficulty d : o.difficulties)
    for (double t : o.auc_thresholds) os << std::right << std::setw(11) << (std::string(DifficultyName(d)) + Label("@", t));
  os << "\n";
  for (const auto& r : reports) {
    os << std::left << std::setw(static_cast<int>(width)) << r.method;
    for (const auto& s : r.summary)
      for (double a : s.auc) os << std::right << std::setw(11) << a;
    os << "\n";
  }

  os << "\nPer pair (means): correct matches within the thresholds, matches, inliers, failures, seconds\n";
  os << std::left << std::setw(static_cast<int>(width)) << "method" << std::setw(8) << "level";
  for (double t : o.correct_thresholds) os << std::right << std::setw(10) << Label("corr@", t);
  os << std::setw(10) << "matches" << std::setw(10) << "inliers" << std::setw(10) << "failed" << std::setw(10)
     << "seconds" << "\n";
  for (const auto& r : reports) {
    for (const auto& s : r.summary) {
      os << std::left << std::setw(static_cast<int>(width)) << r.method << std::setw(8) << DifficultyName(s.difficulty);
      for (double c : s.correct) os << std::right << std::setw(10) << std::setprecision(1) << c;
      os << std::setw(10) << s.matches << std::setw(10) << s.inliers << std::setw(10) << s.failures << std::setw(10)
         << std::setprecision(3) << s.seconds << "\n";
    }
  }
  os << "\nThroughput (every cell of the run, loading included)\n";
  for (const auto& r : reports)
    os << std::left << std::setw(static_cast<int>(width)) << r.method << std::setprecision(1) << r.CellsPerMinute()
       << " cells per minute (" << r.cells.size() << " cells in " << std::setprecision(0) << r.wall_seconds
       << " s)\n";
  return os.str();
}

nlohmann::json ReportToJson(const EvalReport& report) {
  using nlohmann::json;
  const EvalOptions& o = report.options;
  json difficulties = json::array();
  for (Difficulty d : o.difficulties) difficulties.push_back(DifficultyName(d));
  json ransac = RansacJson(o.ransac);
  ransac["method"] = "USAC MAGSAC++";
  json options = {{"method", report.method},
                  {"dataset", report.dataset},
                  {"pairs", report.pairs},
                  {"difficulties", difficulties},
                  {"repeats", o.repeats},
                  {"seed", o.seed},
                  {"max_side", o.max_side},
                  {"auc_thresholds", o.auc_thresholds},
                  {"correct_thresholds", o.correct_thresholds},
                  {"ransac", ransac},
                  {"rotations", o.rotations},
                  {"stop_nfa", o.stop_nfa},
                  {"orientation_scale", o.orientation_scale},
                  {"orientation_keypoints", o.orientation_keypoints},
                  {"refine", o.refine},
                  {"refine_points", o.refine_points},
                  {"rematch", o.rematch},
                  {"verify", o.verify},
                  {"verify_min_inliers", o.verify_options.min_inliers},
                  {"verify_min_score", o.verify_options.min_score},
                  {"verify_sure_score", o.verify_options.sure_score},
                  {"verify_distinct_share", o.verify_options.distinct_share},
                  {"preset", o.preset.empty() ? json(nullptr) : json(o.preset)}};
  json summary = json::object();
  for (const auto& s : report.summary) {
    json entry;
    for (size_t i = 0; i < s.auc.size(); ++i) entry[Label("auc@", o.auc_thresholds[i])] = s.auc[i];
    for (size_t i = 0; i < s.correct.size(); ++i) entry[Label("correct@", o.correct_thresholds[i])] = s.correct[i];
    entry["matches"] = s.matches;
    entry["inliers"] = s.inliers;
    entry["seconds"] = s.seconds;
    entry["cells"] = s.cells;
    entry["failures"] = s.failures;
    summary[DifficultyName(s.difficulty)] = entry;
  }
  json pairs = json::array();
  for (const auto& c : report.cells) {
    json entry = {{"pair", c.pair},
                  {"difficulty", DifficultyName(c.difficulty)},
                  {"repeat", c.repeat},
                  {"seed", c.seed},
                  {"transform", {{"rotation_deg", c.rotation_deg}, {"scale", c.scale}, {"tx", c.tx}, {"ty", c.ty}}},
                  {"keypoints0", c.keypoints0},
                  {"keypoints1", c.keypoints1},
                  {"matches", c.matches},
                  {"inliers", c.inliers},
                  {"found_rotation_deg", c.found_rotation_deg},
                  {"refine_accepted", c.refine_accepted},
                  {"refine_update_px", c.refine_update_px},
                  {"rematch_kept", c.rematch_kept},
                  {"success", c.success},
                  // JSON has no infinity: a failed estimate has error null.
                  {"error", NumberOrNull(c.error)},
                  {"seconds", c.seconds}};
    for (size_t i = 0; i < c.correct.size(); ++i) entry[Label("correct@", o.correct_thresholds[i])] = c.correct[i];
    if (!c.failure.empty()) entry["failure"] = c.failure;
    if (!c.winner.empty()) entry["winner"] = c.winner;
    pairs.push_back(entry);
  }
  return {{"options", options},
          {"method", report.method},
          {"dataset", report.dataset},
          {"summary", summary},
          {"wall_seconds", report.wall_seconds},
          {"cells_per_minute", report.CellsPerMinute()},
          {"pairs", pairs}};
}

}  // namespace mapglue
