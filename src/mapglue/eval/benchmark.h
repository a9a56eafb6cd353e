// The paper's evaluation protocol (section V.A): each aligned pair (or pair made aligned by its
// ground truth) is scaled to a 640 px longer side, the source image is warped by a random
// Easy/Normal/Hard transform, the method matches it against the reference, a robust homography
// is estimated, and the mean corner error against the known total homography is scored by AUC.
#pragma once

#include <cstdint>
#include <functional>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "mapglue/data/dataset.h"
#include "mapglue/geometry/estimator.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/pipeline/method.h"
#include "mapglue/pipeline/pipeline.h"

namespace mapglue {

struct EvalOptions {
  std::vector<Difficulty> difficulties{Difficulty::kEasy, Difficulty::kNormal, Difficulty::kHard};
  int repeats = 5;          // paper: 5 draws per pair and difficulty
  uint64_t seed = 0;        // base seed; each (pair, difficulty, repeat) cell derives its own
  int max_side = 640;       // paper: longer side scaled down to 640 px
  RansacOptions ransac;     // paper: 1.5 px, 10,000 iterations, 0.9999
  // Rotation search (pipeline.h RegistrationOptions); 1 = the paper's protocol; -1: 8 for learned
  // members, 1 for classical ones (as `mapglue match`).
  int rotations = 1;
  double stop_nfa = 0;  // its early stop (RegistrationOptions); 0 tries every rotation
  double orientation_scale = 1;  // its orientation pass's scale (RegistrationOptions); 1: full
  int orientation_keypoints = 1024;  // its keypoints per image (RegistrationOptions; 0: all)
  bool refine = false;      // structure refinement of each estimate (off: the paper's protocol)
  bool refine_points = false;  // sub-cell refinement of the matched points (RegistrationOptions)
  int rematch = 0;          // re-match passes under the estimate (RegistrationOptions); 0: the paper's
  // `mapglue match`'s verification (VerifyRegistration): a refused estimate is a failed cell, and
  // the rotation search and the ensemble choose among verified ones. Off: the paper's protocol.
  bool verify = false;
  VerifyOptions verify_options;
  std::string preset;       // recorded in the output ("match": MatchPreset in mapglue.h)
  std::vector<double> auc_thresholds{3, 5, 10};
  std::vector<double> correct_thresholds{3, 5, 10};
  bool progress = true;     // progress bar on stderr
  // When set, every cell's matches are written there as `<pair>_<difficulty>_<repeat>.json`
  // (image size, true and estimated homography, points, scores, inlier flags), so estimators can
  // be compared offline on identical matches (bench/bench_estimator).
  std::string matches_dir;
  // When set, called before each pair and each cell; a caller that must stop the run early throws
  // from it (the trainer does on SIGINT/SIGTERM, so that a validation pass does not delay a stop).
  std::function<void()> interruption_point;
  void Check() const;
  // The registration stages a member of a cell runs with (RANSAC seed 0: a cell sets its own);
  // `learned`: whether the member is a learned method (rotations -1).
  RegistrationOptions Registration(bool learned = true) const;
};

// One (pair, difficulty, repeat) cell.
struct CellRecord {
  std::string pair;
  Difficulty difficulty = Difficulty::kEasy;
  int repeat = 0;
  uint64_t seed = 0;
  double rotation_deg = 0, scale = 1, tx = 0, ty = 0;  // the drawn transform
  int keypoints0 = 0, keypoints1 = 0, matches = 0, inliers = 0;
  double found_rotation_deg = 0;  // the rotation search's winner (0 without a search)
  bool refine_accepted = false;   // the refinement ran and was accepted
  double refine_update_px = 0;    // its corner move
  int rematch_kept = 0;           // re-match passes kept
  std::string winner;             // an ensemble's chosen method ("" for one method)
  std::vector<int> correct;  // matches within each correct threshold of the truth
  bool success = false;      // a homography was estimated
  double error = 0;          // mean corner error in px (infinity on failure)
  double seconds = 0;        // extraction of both images + matching + estimation
  std::string failure;
};

struct DifficultySummary {
  Difficulty difficulty = Difficulty::kEasy;
  int cells = 0, failures = 0;
  std::vector<double> auc;      // percent, one per auc threshold
  std::vector<double> correct;  // mean per cell, one per correct threshold
  double matches = 0, inliers = 0, seconds = 0;  // means per cell
};

struct EvalReport {
  std::string method;
  std::string dataset;  // the spec it was opened from
  int pairs = 0;
  EvalOptions options;
  std::vector<DifficultySummary> summary;
  std::vector<CellRecord> cells;
  double wall_seconds = 0;  // the whole run, loading included
  double CellsPerMinute() const { return wall_seconds > 0 ? 60.0 * cells.size() / wall_seconds : 0; }
};

// Runs the protocol on every pair. Pairs without ground truth are an Error (nothing to score).
EvalReport RunBenchmark(const Dataset& dataset, const std::string& dataset_spec, Method& method,
                        const EvalOptions& options);

// The same with several methods as one ensemble (named "a+b"): each cell keeps the registration
// that RegisterEnsemble (pipeline.h) keeps.
EvalReport RunBenchmark(const Dataset& dataset, const std::string& dataset_spec, const std::vector<Method*>& methods,
                        const EvalOptions& options);

// Reads one cell file written through EvalOptions::matches_dir. Throws Error naming the file when it
// is unreadable or malformed.
struct CellMatches {
  std::string pair;
  Difficulty difficulty = Difficulty::kEasy;
  int repeat = 0;
  cv::Size size;                   // the warped source image (image0 of the cell)
  Homography truth, estimate;      // image1 from the warped image0; estimate: identity on failure
  bool success = false;            // the cell's verdict (with EvalOptions::verify, after the verification)
  std::vector<cv::Point2f> points0, points1;
  std::vector<float> scores;
  std::vector<bool> inliers;
};
CellMatches ReadCellMatches(const std::string& path);

// The estimator's settings as written in eval's and match's JSON (eval adds the method's name).
nlohmann::json RansacJson(const RansacOptions& options);

// Table II-style text: one row per report, AUC@thresholds per difficulty; then correct matches,
// matches, inliers and seconds per pair.
std::string FormatTables(const std::vector<EvalReport>& reports);

// {"options": {...}, "method", "dataset", "summary": {"easy": {"auc@3": ...}}, "pairs": [...]}.
nlohmann::json ReportToJson(const EvalReport& report);

}  // namespace mapglue
