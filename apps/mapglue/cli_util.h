// Small helpers shared by the subcommands.
#pragma once

#include <CLI/CLI.hpp>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <memory>
#include <string>
#include <vector>

#include "mapglue/core/json_util.h"
#include "mapglue/geometry/homography.h"
#include "mapglue/pipeline/method.h"
#include "mapglue/pipeline/pipeline.h"

namespace mapglue::cli {

// The registration stages' options of `match` and `demo`. Their estimator defaults differ from the
// paper's protocol (homography, 1.5 px, which `eval` keeps): on the validation pairs (SRIF
// Optical-Map 121-150, NIR-VIS-RS 58-72; bench_estimator on identical matches) an affine model at
// 5 px with the robust refit at 8 px doubles or triples AUC@5 for the shipped model and SIFT alike.
struct RegistrationFlags {
  int rotations = -1;  // -1: 4 for learned methods, 1 for classical ones
  std::string sampler = "uniform";
  double refit = 8;  // RansacOptions::refit_scale
  std::string model = "affine";
  std::string refine = "on";
  bool draw_outliers = false;
  VerifyOptions verify;

  void Add(CLI::App* sub) {
    sub->add_option("--rotations", rotations,
                    "Rotation search: image0 turned by k * 360 / N (N = 1, 2, 4, 8); default 4 for learned "
                    "methods, 1 for classical ones");
    sub->add_option("--ransac-sampler", sampler, "uniform, or prosac (most confident matches sampled first)")
        ->capture_default_str();
    sub->add_option("--ransac-refit", refit,
                    "Robust refit of the consensus homography over all matches within this many px (0 = off)")
        ->capture_default_str();
    sub->add_option("--ransac-model", model, "affine (6 parameters: orthorectified imagery, maps, satellite scenes), or homography "
                    "(8: oblique views)")
        ->check(CLI::IsMember({"homography", "affine"}))
        ->capture_default_str();
    sub->add_option("--refine", refine, "Structure refinement of the homography: on or off")
        ->check(CLI::IsMember({"on", "off"}))
        ->capture_default_str();
    sub->add_flag("--draw-outliers", draw_outliers, "matches.png: draw the outliers too (faint red)");
    sub->add_option("--min-inliers", verify.min_inliers, "A success needs at least this many inliers")
        ->capture_default_str();
    sub->add_option("--min-verification", verify.min_score,
                    "A success needs the images' structure NCC under H to reach this")
        ->capture_default_str();
  }
  // The estimator settings the flags start from (--ransac-threshold etc. override them).
  static RansacOptions DefaultRansac() {
    RansacOptions r;
    r.threshold = 5;
    return r;
  }
  RegistrationOptions Resolve(const std::string& method, const RansacOptions& ransac) const {
    RegistrationOptions o;
    o.rotations = rotations != -1 ? rotations : (IsLearnedMethod(method) ? 4 : 1);
    o.ransac = ransac;
    o.ransac.sampler = sampler;
    o.ransac.refit_scale = refit;
    o.ransac.model = model;
    o.refine = refine == "on";
    o.Check();
    verify.Check();
    return o;
  }
  // One member per '+'-joined method, each with its own defaults.
  std::vector<EnsembleMember> Members(const std::vector<std::unique_ptr<Method>>& methods,
                                      const RansacOptions& ransac) const {
    std::vector<EnsembleMember> members;
    for (const auto& m : methods) members.push_back({m.get(), Resolve(m->name(), ransac), nullptr});
    return members;
  }
};

// Starts an output set in `dir`: removes an earlier run's result.json and overlay.png first, so
// that, with result.json written last, a reader never sees one run's result beside another's
// pictures (result.json present = the set is whole).
inline void BeginOutputSet(const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  std::filesystem::remove(dir / "result.json");
  std::filesystem::remove(dir / "overlay.png");
}

// The refinement of a result (null when it did not run).
inline nlohmann::json RefinementJson(const PairResult& r) {
  if (!r.refined) return nullptr;
  const RefineHomographyResult& f = r.refinement;
  nlohmann::json j = {{"accepted", f.accepted},     {"iterations", f.iterations}, {"samples", f.num_samples},
                      {"score_before", f.score_before}, {"score_after", f.score_after}, {"update_px", f.update_px},
                      {"overlap", f.overlap},       {"seconds", r.refine_seconds}};
  if (!f.accepted) j["reason"] = f.reason;
  return j;
}

// The members of an ensemble and the winner (null for one method).
inline nlohmann::json EnsembleJson(const EnsembleResult& e) {
  if (e.candidates.size() < 2) return nullptr;
  nlohmann::json candidates = nlohmann::json::array();
  for (const auto& c : e.candidates)
    candidates.push_back({{"method", c.method},
                          {"success", c.success},
                          {"matches", c.matches},
                          {"inliers", c.inliers},
                          {"rotation_deg", c.rotation_deg},
                          {"verification_score", c.score},
                          {"seconds", c.seconds}});
  return {{"winner", e.candidates[e.winner].method}, {"candidates", candidates}};
}

// The rotation search of a result: the winning angle and every candidate.
inline nlohmann::json RotationJson(const PairResult& r) {
  nlohmann::json candidates = nlohmann::json::array();
  for (const auto& c : r.rotations)
    candidates.push_back({{"angle_deg", c.angle_deg},
                          {"matches", c.matches},
                          {"inliers", c.inliers},
                          {"residual_px", c.residual_px},
                          {"success", c.success}});
  return {{"angle_deg", r.rotation_deg}, {"candidates", candidates}};
}

}  // namespace mapglue::cli
