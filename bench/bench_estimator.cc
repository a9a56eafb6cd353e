// The estimator, measured on identical matches (issue: registration that lands). `mapglue eval
// --save-matches DIR` writes every cell's matches and true homography; this program re-estimates
// each cell with several estimator settings and prints the paper's AUC of the mean corner error per
// setting and difficulty, so estimators compare without the matching's cost or randomness.
//
// ./build/bench/bench_estimator DIR [DIR...]; DIR may be A+B: the same cells of two methods, matches pooled.
// Settings: MAGSAC++ at 1.5 (the paper), 3 and 5 px, homography and affine models, each with and
// without the final robust refit (RansacOptions::refit_scale) at several scales; "as run" is the estimate stored by eval; "oracle
// refit S" starts the refit from the true H: how precise the matches can be at best, not a method.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "mapglue/core/error.h"
#include "mapglue/core/text.h"
#include "mapglue/eval/benchmark.h"
#include "mapglue/geometry/estimator.h"
#include "mapglue/geometry/metrics.h"
#include "bench_main.h"

namespace mapglue {
namespace {

struct Setting {
  std::string name;
  RansacOptions ransac;
  bool as_run = false;
  double oracle_scale = 0;  // > 0: no estimator, the refit started from the truth (a bound, not a method)
};

std::vector<Setting> Settings() {
  std::vector<Setting> s;
  s.push_back({"as run", {}, true});
  for (double scale : {3.0, 5.0, 8.0}) s.push_back({"oracle refit " + std::to_string(static_cast<int>(scale)), {}, false, scale});
  for (double threshold : {1.5, 3.0, 5.0}) {
    for (double refit : {0.0, 3.0, 5.0, 8.0}) {
      if (refit > 0 && refit < threshold) continue;
      for (const char* model : {"homography", "affine"}) {
        Setting x;
        x.ransac.threshold = threshold;
        x.ransac.refit_scale = refit;
        x.ransac.model = model;
        char name[64];
        std::snprintf(name, sizeof name, "%s %.1f refit %s", x.ransac.model == "affine" ? "affine" : "magsac",
                      threshold, refit > 0 ? std::to_string(static_cast<int>(refit)).c_str() : "off");
        x.name = name;
        s.push_back(x);
      }
    }
  }
  return s;
}

int Run(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s DIR [DIR...]   (folders written by mapglue eval --save-matches)\n", argv[0]);
    return 1;
  }
  std::vector<CellMatches> cells;
  for (int a = 1; a < argc; ++a) {
    // "A+B": the cells of folders A and B with the same file name, their matches pooled (an
    // ensemble that estimates once from every member's matches; its "as run" row is A's).
    const std::vector<std::string> folders = Split(argv[a], '+');
    for (const auto& folder : folders) Require(std::filesystem::is_directory(folder), folder, ": not a folder");
    std::vector<std::string> names;
    for (const auto& e : std::filesystem::directory_iterator(folders[0]))
      if (e.path().extension() == ".json") names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    for (const auto& name : names) {
      CellMatches cell = ReadCellMatches(folders[0] + "/" + name);
      for (size_t f = 1; f < folders.size(); ++f) {
        const CellMatches other = ReadCellMatches(folders[f] + "/" + name);
        Require(cv::norm(other.truth - cell.truth) < 1e-6, folders[f], "/", name, ": another cell (truth differs)");
        cell.points0.insert(cell.points0.end(), other.points0.begin(), other.points0.end());
        cell.points1.insert(cell.points1.end(), other.points1.begin(), other.points1.end());
        cell.scores.insert(cell.scores.end(), other.scores.begin(), other.scores.end());
        cell.inliers.insert(cell.inliers.end(), other.inliers.begin(), other.inliers.end());
      }
      cells.push_back(std::move(cell));
    }
  }
  Require(!cells.empty(), "no cell files found");
  std::printf("%zu cells\n", cells.size());
  const std::vector<double> thresholds{3, 5, 10};
  const Difficulty levels[] = {Difficulty::kEasy, Difficulty::kNormal, Difficulty::kHard};
  std::printf("| setting | Easy AUC@3/5/10 | Normal | Hard | median err px | inliers |\n|---|---|---|---|---|---|\n");
  for (const Setting& setting : Settings()) {
    std::map<Difficulty, std::vector<double>> errors;
    std::vector<double> all;
    double inliers = 0;
    for (const CellMatches& c : cells) {
      double error = std::numeric_limits<double>::infinity();
      if (setting.oracle_scale > 0) {
        int near = 0;
        for (size_t i = 0; i < c.points0.size(); ++i)
          near += cv::norm(Project(c.truth, cv::Point2d(c.points0[i])) - cv::Point2d(c.points1[i])) < setting.oracle_scale;
        if (near >= 8)
          error = MeanCornerError(RefitHomography(c.truth, c.points0, c.points1, setting.oracle_scale), c.truth, c.size);
      } else if (setting.as_run) {
        if (c.success) error = MeanCornerError(c.estimate, c.truth, c.size);
        inliers += std::count(c.inliers.begin(), c.inliers.end(), true);
      } else {
        const HomographyResult r = EstimateHomography(c.points0, c.points1, setting.ransac, c.scores);
        if (r.success) error = MeanCornerError(r.H, c.truth, c.size);
        inliers += r.num_inliers;
      }
      errors[c.difficulty].push_back(error);
      all.push_back(error);
    }
    std::printf("| %s |", setting.name.c_str());
    for (Difficulty d : levels) {
      if (errors[d].empty()) {
        std::printf(" - |");
        continue;
      }
      const auto auc = PoseAuc(errors[d], thresholds);
      std::printf(" %.1f / %.1f / %.1f |", 100 * auc[0], 100 * auc[1], 100 * auc[2]);
    }
    std::nth_element(all.begin(), all.begin() + all.size() / 2, all.end());
    std::printf(" %.2f | %.0f |\n", all[all.size() / 2], inliers / cells.size());
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace
}  // namespace mapglue

int main(int argc, char** argv) { return mapglue::bench::RunMain("bench_estimator", mapglue::Run, argc, argv); }
