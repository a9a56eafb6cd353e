// Small helpers shared by the subcommands.
#pragma once

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <string>

#include "mapglue/core/json_util.h"
#include "mapglue/geometry/homography.h"
#include "mapglue/pipeline/method.h"
#include "mapglue/pipeline/pipeline.h"

namespace mapglue::cli {

// The registration stages' options of `match` and `demo`.
struct RegistrationFlags {
  int rotations = -1;  // -1: 4 for learned methods, 1 for classical ones
  std::string sampler = "uniform";
  bool draw_outliers = false;

  void Add(CLI::App* sub) {
    sub->add_option("--rotations", rotations,
                    "Rotation search: image0 turned by k * 360 / N (N = 1, 2, 4, 8); default 4 for learned "
                    "methods, 1 for classical ones");
    sub->add_option("--ransac-sampler", sampler, "uniform, or prosac (most confident matches sampled first)")
        ->capture_default_str();
    sub->add_flag("--draw-outliers", draw_outliers, "matches.png: draw the outliers too (faint red)");
  }
  RegistrationOptions Resolve(const std::string& method, const RansacOptions& ransac) const {
    RegistrationOptions o;
    o.rotations = rotations != -1 ? rotations : (IsLearnedMethod(method) ? 4 : 1);
    o.ransac = ransac;
    o.ransac.sampler = sampler;
    o.Check();
    return o;
  }
};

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
