// The tile-record store of the annotation pipeline: where each tile's files and record live under
// the output folder OUT, and reading and writing them (the layout is described in annotate.h).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/annotate/tiling.h"
#include "mapglue/geometry/homography.h"

namespace mapglue {

// How far a tile is processed. Later stages include the earlier ones.
enum class AnnotateStage { kTiled = 0, kRefined = 1, kValidated = 2 };

std::string StageName(AnnotateStage stage);

// One grid cell of one scene.
struct TileRecord {
  int scene = 0, index = 0, row = 0, col = 0;
  std::string status;  // "kept", "rejected", "skipped_outside", "skipped_empty"
  AnnotateStage stage = AnnotateStage::kTiled;
  std::string reason;  // why rejected or skipped; the validation summary when kept
  std::string folder;  // relative to OUT ("000/5" or "rejected/000/5"); empty when skipped
  cv::Rect src_rect, ref_rect;
  double empty_src = 0, empty_ref = 0;
  Homography H_coarse = Homography::eye();  // tile homography from the coarse H
  Homography H = Homography::eye();         // current (refined) tile homography
  // Refinement (when run).
  bool refined = false;
  std::string refine_method = "dense";                                // and the validation's
  int refine_iterations = 0, refine_matches = 0, refine_inliers = 0;  // matches, inliers: patches
  double refine_rms_px = 0, refine_last_update_px = 0, refine_shift_px = 0;
  int refine_samples = 0;                                  // dense
  double refine_score_before = 0, refine_score_after = 0;  // dense
  // Validation (when run).
  bool validated = false;
  double drift_px = 0;
  double score = 0, psr = 0, sidelobe_max = 0, offset_px = 0;  // dense
  double log10_nfa = 0, nfa_epsilon_px = 0;                    // patches
  int nfa_n = 0, nfa_k = 0;
};

// Cells by status.
struct TileCounts {
  int kept = 0, rejected = 0, skipped_outside = 0, skipped_empty = 0;
  void Add(const TileRecord& record);
};

// "NNN", the folder of a scene.
std::string SceneName(int scene);

// The record of one cell from OUT/NNN/.state/k.json; false when there is none. Throws Error when
// it is unreadable.
bool ReadTileRecord(const std::string& out_dir, int scene, int index, TileRecord* record);
// Writes the cell's record atomically (last, as the done marker).
void WriteTileRecord(const std::string& out_dir, const TileRecord& record);

// The tile's L and R from its folder (the recorded one, else the kept or rejected one); updates
// record->folder to where they were found. False when neither holds both images.
bool LoadTileImages(const std::string& out_dir, TileRecord* record, cv::Mat* L, cv::Mat* R);

// Puts the tile in the folder its status calls for (kept or rejected): moves the folder it is in
// when `images_written`, else writes L and R there; then writes its H_R_from_L.txt and, last, its
// record.
void SaveTile(const std::string& out_dir, TileRecord* record, const cv::Mat& L, const cv::Mat& R, bool images_written);

// Records OUT/NNN/annotate.json (inputs, coarse H, tile geometry) for a new scene, or checks that an
// existing scene was made the same way, so a resumed run cannot mix two setups. Throws Error when
// it was not.
void RecordSceneSettings(const std::string& out_dir, int scene, const TileOptions& tile, const std::string& src,
                         const std::string& ref, const cv::Size& src_size, const cv::Size& ref_size,
                         const Homography& H_ref_from_src);

// All records under OUT (every scene), by scene and index.
std::vector<TileRecord> ReadTileRecords(const std::string& out_dir);

// Writes OUT/report.json from the records.
void WriteAnnotateReport(const std::string& out_dir);

}  // namespace mapglue
