// The MapData annotation pipeline: tiles cut from a large source/reference pair with the coarse H,
// refined, validated and written in the MapData layout, resumably.
//
// Output folder OUT:
//   OUT/NNN/k/L.png, R.png, H_R_from_L.txt   kept tile pairs (NNN scene, k tile index)
//   OUT/rejected/NNN/k/...                   rejected pairs, same files, for manual re-inspection
//   OUT/NNN/.state/k.json                    one record per grid cell (also skipped ones), written
//                                            last: the done marker that resuming relies on
//   OUT/NNN/annotate.json                    the scene's inputs, coarse H and tile geometry
//   OUT/report.json                          every tile of every scene: status, residuals, NFA, reason
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/annotate/coarse.h"
#include "mapglue/annotate/refine.h"
#include "mapglue/annotate/tile_store.h"  // TileRecord, AnnotateStage, ReadTileRecords, WriteAnnotateReport
#include "mapglue/annotate/tiling.h"
#include "mapglue/annotate/validate.h"
#include "mapglue/geometry/homography.h"

namespace mapglue {

struct AnnotateOptions {
  TileOptions tile;
  RefineOptions refine;
  ValidateOptions validate;
  int scene = 0;  // NNN of the output folders, 0..999
  bool progress = true;
  void Check() const;
};

// kept, rejected, skipped_outside, skipped_empty: cells by status (TileCounts).
struct AnnotateSummary : TileCounts {
  int tiles = 0;                    // grid cells
  int resumed = 0;                  // cells already done by an earlier run (not redone)
  int processed = 0;                // cells worked on by this run
  std::vector<TileRecord> records;  // this scene's cells (or all scenes' for ProcessTiles), by index
};

// Cuts the scene's tiles (windowed reads) and takes each to `stage`. Cells whose record already
// reaches `stage` are not redone. Throws Error when OUT holds this scene made with another coarse
// H or tile geometry. Rewrites OUT/report.json.
AnnotateSummary AnnotateScene(const std::string& src_path, const std::string& ref_path,
                              const Homography& H_ref_from_src, const std::string& out_dir,
                              const AnnotateOptions& options, AnnotateStage stage = AnnotateStage::kValidated);

// Takes the existing tiles in OUT (scene `scene`, or all when < 0) to `stage` (refine and/or
// validate), from their saved images. Rewrites OUT/report.json.
AnnotateSummary ProcessTiles(const std::string& out_dir, int scene, const AnnotateOptions& options,
                             AnnotateStage stage);

// Coarse result as JSON (H, per-point residuals, warnings) and back.
void WriteCoarseJson(const std::string& path, const CoarseResult& result, const std::vector<ControlPoint>& points,
                     const std::string& points_file);
Homography ReadCoarseHomography(const std::string& path);

}  // namespace mapglue
