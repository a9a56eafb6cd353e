// `mapglue eval`: the paper's benchmark (section V.A) of one or more methods on one dataset.
#include <filesystem>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "commands.h"
#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/data/dataset.h"
#include "mapglue/eval/benchmark.h"
#include "mapglue/mapglue.h"

namespace mapglue::cli {
namespace {

std::vector<std::string> SplitCommas(const std::string& text) {
  std::vector<std::string> parts;
  std::stringstream in(text);
  std::string part;
  while (std::getline(in, part, ','))
    if (!part.empty()) parts.push_back(part);
  return parts;
}

class EvalCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override {
    CLI::App* sub = app.add_subcommand("eval", "Benchmark methods with the paper's protocol (AUC of corner error)");
    sub->add_option("--dataset", dataset_,
                    "KIND:PATH with KIND one of srif, nirvis, mapdata, aligned (DIR0,DIR1), "
                    "suffix (DIR,SUF0,SUF1), csv (FILE)")
        ->required();
    given_["method"] = sub->add_option("--method", methods_, "Method, or several separated by commas")->capture_default_str();
    sub->add_option("--difficulty", difficulties_, "Comma-separated: easy,normal,hard")->capture_default_str();
    sub->add_option("--repeats", options_.repeats, "Random transforms per pair and difficulty")->capture_default_str();
    sub->add_option("--seed", options_.seed, "Base seed (same seed, same numbers)")->capture_default_str();
    sub->add_option("--pairs", pairs_, "1-based positions to keep, e.g. 121-150 or 1,4,10-20");
    sub->add_option("--max-side", options_.max_side, "Longer side images are scaled down to")->capture_default_str();
    sub->add_option("--max-keypoints", method_options_.max_keypoints, "Keypoints per image")->capture_default_str();
    given_["ransac_threshold"] = sub->add_option("--ransac-threshold", options_.ransac.threshold, "Inlier threshold (px)")->capture_default_str();
    sub->add_option("--ransac-iterations", options_.ransac.max_iterations)->capture_default_str();
    sub->add_option("--ransac-confidence", options_.ransac.confidence)->capture_default_str();
    given_["ransac_refit"] = sub->add_option("--ransac-refit", options_.ransac.refit_scale,
                    "Robust refit of the consensus homography over all matches within this many px (0 = off, "
                    "the paper's protocol)")
        ->capture_default_str();
    given_["ransac_model"] = sub->add_option("--ransac-model", options_.ransac.model,
                    "homography (the paper's protocol), or affine (6 parameters)")
        ->check(CLI::IsMember({"homography", "affine"}))
        ->capture_default_str();
    sub->add_option("--ransac-sampler", options_.ransac.sampler,
                    "uniform, or prosac (most confident matches sampled first)")
        ->capture_default_str();
    given_["refine"] = sub->add_option("--refine", refine_, "Structure refinement of each estimate: on or off (the paper's protocol)")
        ->check(CLI::IsMember({"on", "off"}))
        ->capture_default_str();
    given_["refine_points"] = sub->add_option("--refine-points", refine_points_,
                    "Sub-cell refinement of the matched points on image1's descriptor map: on or off (the paper's "
                    "protocol)")
        ->check(CLI::IsMember({"on", "off"}))
        ->capture_default_str();
    sub->add_option("--fine-matching", fine_matching_,
                    "A model's fine matching head (when its file has one): on, or off for matches at the "
                    "detector's pixels")
        ->check(CLI::IsMember({"on", "off"}))
        ->capture_default_str();
    given_["rematch"] = sub->add_option("--rematch", options_.rematch,
                    "Re-match passes under the estimate: image0 warped onto image1 by H and matched again "
                    "(0: the paper's protocol)")
        ->capture_default_str();
    given_["rotations"] = sub->add_option("--rotations", options_.rotations,
                    "Rotation search: image0 turned by k * 360 / N (N = 1, 2, 4, 8); 1 is the paper's protocol")
        ->capture_default_str();
    given_["stop_nfa"] = sub->add_option("--stop-nfa", options_.stop_nfa,
                    "Early stop: a rotation or ensemble member whose matches reach this log10 NFA ends the "
                    "search (0: try all)")
        ->capture_default_str();
    given_["orientation_scale"] =
        sub->add_option("--orientation-scale", options_.orientation_scale,
                        "The rotation search's candidates matched with both images scaled by this, the best at "
                        "full resolution (1: all at full)")
            ->capture_default_str();
    given_["orientation_keypoints"] =
        sub->add_option("--orientation-keypoints", options_.orientation_keypoints,
                        "At most this many keypoints per image in the rotation search's orientation pass (0: all)")
            ->capture_default_str();
    sub->add_option("--weights,--model", method_options_.weights, "Weights / model file of a learned method");
    sub->add_option("--semantic", method_options_.semantic_weights, "MobileSAM image encoder (semantic models)");
    sub->add_option("--device", method_options_.device, "cpu or cuda (learned methods)")->capture_default_str();
    sub->add_option("--precision", method_options_.precision, "Matcher arithmetic: auto, fp32 or bf16")
        ->capture_default_str();
    sub->add_option("--save-matches", options_.matches_dir,
                    "Write every cell's matches, true and estimated H as JSON into this folder");
    sub->add_option("--out", out_, "Write the options, summary and every per-pair number as JSON");
    given_["verify"] =
        sub->add_option("--verify", verify_,
                        "match's verification: a refused estimate is a failed cell (off: the paper's protocol)")
            ->check(CLI::IsMember({"on", "off"}))
            ->capture_default_str();
    sub->add_option("--sure-verification", options_.verify_options.sure_score,
                    "With --verify on: under this structure NCC a rotation search's registration also needs its "
                    "matches to back it twice as strongly as any other orientation's H (match's "
                    "--sure-verification; -1: off)")
        ->capture_default_str();
    sub->add_option("--preset", preset_,
                    "match: every registration setting of `mapglue match`'s defaults (method, estimator, "
                    "rotation search, re-match, refinements, verification); flags given explicitly override it")
        ->check(CLI::IsMember({"match"}));
    sub->add_flag("--quiet", quiet_, "No progress bar");
    return sub;
  }

  int Run() override {
    if (preset_ == "match") ApplyMatchPreset();
    options_.verify = verify_ == "on";
    options_.difficulties.clear();
    for (const auto& d : SplitCommas(difficulties_)) options_.difficulties.push_back(ParseDifficulty(d));
    options_.progress = !quiet_;
    options_.refine = refine_ == "on";
    options_.refine_points = refine_points_ == "on";
    method_options_.fine_matching = fine_matching_ == "on";
    options_.Check();
    Dataset dataset = OpenDataset(dataset_);
    if (!pairs_.empty()) dataset = SelectPairs(dataset, pairs_);
    const auto methods = SplitCommas(methods_);
    if (methods.empty()) throw Error("--method: no method given");
    // Every method and the output path are checked before the first pair, so a bad one at the
    // end of the list does not cost the runs before it.
    Require(out_.empty() || !std::filesystem::is_directory(out_), "--out ", out_,
            " is a folder; give the JSON file to write");
    std::vector<std::vector<std::unique_ptr<Method>>> built;
    for (const auto& name : methods) built.push_back(MakeMethods(name, method_options_));
    std::vector<EvalReport> reports;
    std::vector<nlohmann::json> method_json;
    for (const auto& members : built) {
      // "a+b": an ensemble, each cell keeping the best verified registration of its members.
      std::vector<Method*> pointers;
      for (const auto& m : members) pointers.push_back(m.get());
      reports.push_back(RunBenchmark(dataset, dataset_, pointers, options_));
      method_json.push_back(MethodOptionsJson(members, method_options_));
    }
    std::cout << FormatTables(reports);
    if (!out_.empty()) {
      nlohmann::json out;
      std::vector<nlohmann::json> runs;
      for (size_t i = 0; i < reports.size(); ++i) {
        runs.push_back(ReportToJson(reports[i]));
        runs.back()["options"]["method_options"] = method_json[i];
      }
      if (runs.size() == 1) {
        out = runs.front();
      } else {
        out["runs"] = runs;
      }
      WriteTextAtomically(out_, out.dump(1) + "\n");
      std::cerr << "wrote " << out_ << "\n";
    }
    return 0;
  }

 private:
  bool Given(const std::string& key) const { return given_.at(key)->count() > 0; }

  // MatchPreset's settings for every flag of them not given on the command line.
  void ApplyMatchPreset() {
    const EvalOptions p = MatchPreset(EvalOptions{});
    if (!Given("method")) methods_ = MatchOptions().method;
    if (!Given("ransac_threshold")) options_.ransac.threshold = p.ransac.threshold;
    if (!Given("ransac_refit")) options_.ransac.refit_scale = p.ransac.refit_scale;
    if (!Given("ransac_model")) options_.ransac.model = p.ransac.model;
    if (!Given("refine")) refine_ = p.refine ? "on" : "off";
    if (!Given("refine_points")) refine_points_ = p.refine_points ? "on" : "off";
    if (!Given("rematch")) options_.rematch = p.rematch;
    if (!Given("rotations")) options_.rotations = p.rotations;
    if (!Given("stop_nfa")) options_.stop_nfa = p.stop_nfa;
    if (!Given("orientation_scale")) options_.orientation_scale = p.orientation_scale;
    if (!Given("orientation_keypoints")) options_.orientation_keypoints = p.orientation_keypoints;
    if (!Given("verify")) verify_ = p.verify ? "on" : "off";
    const double sure_score = options_.verify_options.sure_score;  // the flag's value, or its default
    options_.verify_options = p.verify_options;
    options_.verify_options.sure_score = sure_score;
    options_.preset = p.preset;
  }

  std::map<std::string, CLI::Option*> given_;
  std::string preset_, verify_ = "off";
  std::string dataset_, methods_ = "sift", difficulties_ = "easy,normal,hard", pairs_, out_;
  bool quiet_ = false;
  std::string refine_ = "off", refine_points_ = "off", fine_matching_ = "on";
  EvalOptions options_;
  MethodOptions method_options_;
};

}  // namespace

std::unique_ptr<Command> MakeEvalCommand() { return std::make_unique<EvalCommand>(); }

}  // namespace mapglue::cli
