#include "mapglue/annotate/annotate.h"

#include <algorithm>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/json_util.h"
#include "mapglue/core/progress.h"
#include "mapglue/io/raster.h"

using nlohmann::json;

namespace mapglue {
namespace {

// Refines and/or validates up to `stage`, then writes the tile's files and, last, its record.
void AdvanceTile(const std::string& out_dir, TileRecord* t, const cv::Mat& L, const cv::Mat& R, bool images_written,
                 const AnnotateOptions& options, AnnotateStage stage) {
  if (t->stage < AnnotateStage::kRefined && stage >= AnnotateStage::kRefined && t->status != "rejected") {
    const RefineResult r = RefineTile(L, R, t->H, options.refine);
    t->refined = true;
    t->refine_method = RefineMethodName(options.refine.method);
    t->refine_iterations = r.iterations;
    t->refine_samples = r.num_samples;
    t->refine_score_before = r.score_before;
    t->refine_score_after = r.score_after;
    t->refine_matches = r.num_matches;
    t->refine_inliers = r.num_inliers;
    t->refine_rms_px = r.residual_rms_px;
    t->refine_last_update_px = r.last_update_px;
    t->refine_shift_px = r.total_update_px;
    if (r.success) {
      t->H = r.H;
    } else {
      t->status = "rejected";
      t->reason = "refinement failed: " + r.failure;
    }
    t->stage = AnnotateStage::kRefined;
  }
  if (t->stage < AnnotateStage::kValidated && stage >= AnnotateStage::kValidated) {
    if (t->status != "rejected") {
      const ValidationResult v = ValidateTile(L, R, t->H, options.refine, options.validate, &t->H_coarse);
      t->validated = true;
      t->refine_method = RefineMethodName(options.refine.method);
      t->score = v.score;
      t->psr = v.psr;
      t->sidelobe_max = v.sidelobe_max;
      t->offset_px = v.offset_px;
      t->log10_nfa = v.nfa.log10_nfa;
      t->nfa_n = v.nfa.n;
      t->nfa_k = v.nfa.k;
      t->nfa_epsilon_px = v.nfa.epsilon_px;
      t->drift_px = v.drift_px;
      t->status = v.accepted ? "kept" : "rejected";
      t->reason = v.reason;
    }
    t->stage = AnnotateStage::kValidated;
  }
  SaveTile(out_dir, t, L, R, images_written);
}

std::string ProgressStatus(const AnnotateSummary& s) {
  return detail::Concat("kept ", s.kept, ", rejected ", s.rejected, ", skipped ", s.skipped_outside + s.skipped_empty);
}

}  // namespace

void AnnotateOptions::Check() const {
  tile.Check();
  refine.Check();
  validate.Check();
  Require(scene >= 0 && scene <= 999, "scene must be 0..999 (the NNN folder), got ", scene);
}

AnnotateSummary AnnotateScene(const std::string& src_path, const std::string& ref_path,
                              const Homography& H_ref_from_src, const std::string& out_dir,
                              const AnnotateOptions& options, AnnotateStage stage) {
  options.Check();
  const RasterReader src(src_path), ref(ref_path);
  RecordSceneSettings(out_dir, options.scene, options.tile, src_path, ref_path, src.size(), ref.size(), H_ref_from_src);
  const auto plans = PlanTiles(src.size(), ref.size(), H_ref_from_src, options.tile);
  AnnotateSummary s;
  s.tiles = static_cast<int>(plans.size());
  std::unique_ptr<Progress> progress;
  if (options.progress) progress = std::make_unique<Progress>("annotate " + SceneName(options.scene), s.tiles);
  for (const auto& plan : plans) {
    TileRecord t;
    const bool have = ReadTileRecord(out_dir, options.scene, plan.index, &t);
    cv::Mat L, R;
    bool images_written = false;
    if (have && (t.status.rfind("skipped", 0) == 0 || t.stage >= stage)) {
      ++s.resumed;
    } else {
      ++s.processed;
      if (have && LoadTileImages(out_dir, &t, &L, &R)) {
        images_written = true;
      } else {
        t = TileRecord();
        t.scene = options.scene;
        t.index = plan.index;
        t.row = plan.row;
        t.col = plan.col;
        t.src_rect = plan.src_rect;
        t.ref_rect = plan.ref_rect;
        t.H_coarse = t.H = plan.H_tile;
        t.stage = AnnotateStage::kTiled;
        if (!plan.inside) {
          t.status = "skipped_outside";
          t.reason = "the reference tile leaves the reference image";
        } else {
          L = src.Read(plan.src_rect);
          R = ref.Read(plan.ref_rect);
          t.empty_src = EmptyFraction(L, options.tile.empty_level);
          t.empty_ref = EmptyFraction(R, options.tile.empty_level);
          if (std::max(t.empty_src, t.empty_ref) > options.tile.max_empty_fraction) {
            t.status = "skipped_empty";
            t.reason = cv::format("%.0f %% of L and %.0f %% of R are empty (limit %.0f %%)", 100 * t.empty_src,
                                  100 * t.empty_ref, 100 * options.tile.max_empty_fraction);
          } else {
            t.status = "kept";
            t.reason = "tiled from the coarse homography";
          }
        }
      }
      if (t.status.rfind("skipped", 0) == 0) {
        WriteTileRecord(out_dir, t);
      } else {
        AdvanceTile(out_dir, &t, L, R, images_written, options, stage);
      }
    }
    s.Add(t);
    s.records.push_back(t);
    if (progress) progress->Advance(1, ProgressStatus(s));
  }
  if (progress) progress->Finish(ProgressStatus(s));
  WriteAnnotateReport(out_dir);
  return s;
}

AnnotateSummary ProcessTiles(const std::string& out_dir, int scene, const AnnotateOptions& options,
                             AnnotateStage stage) {
  options.Check();
  std::vector<TileRecord> records = ReadTileRecords(out_dir);
  if (scene >= 0)
    records.erase(std::remove_if(records.begin(), records.end(), [&](const TileRecord& t) { return t.scene != scene; }),
                  records.end());
  Require(!records.empty(), out_dir, ": no tiles", scene >= 0 ? " of scene " + SceneName(scene) : std::string(),
          " (run `mapglue annotate tile` first)");
  AnnotateSummary s;
  s.tiles = static_cast<int>(records.size());
  std::unique_ptr<Progress> progress;
  if (options.progress) progress = std::make_unique<Progress>("annotate " + StageName(stage), s.tiles);
  for (auto& t : records) {
    if (t.status.rfind("skipped", 0) == 0 || t.stage >= stage) {
      ++s.resumed;
    } else {
      ++s.processed;
      cv::Mat L, R;
      Require(LoadTileImages(out_dir, &t, &L, &R), "tile ", SceneName(t.scene), "/", t.index,
              ": L.png / R.png not found under ", out_dir, " (", t.folder, ")");
      AdvanceTile(out_dir, &t, L, R, true, options, stage);
    }
    s.Add(t);
    if (progress) progress->Advance(1, ProgressStatus(s));
  }
  if (progress) progress->Finish(ProgressStatus(s));
  s.records = records;
  WriteAnnotateReport(out_dir);
  return s;
}

void WriteCoarseJson(const std::string& path, const CoarseResult& result, const std::vector<ControlPoint>& points,
                     const std::string& points_file) {
  json pts = json::array();
  for (size_t i = 0; i < points.size() && i < result.residuals.size(); ++i) {
    const auto& r = result.residuals[i];
    pts.push_back({{"index", i + 1},
                   {"line", r.line},
                   {"src", {points[i].src.x, points[i].src.y}},
                   {"ref", {points[i].ref.x, points[i].ref.y}},
                   {"residual_px", NumberOrNull(r.residual)},
                   {"inlier", r.inlier}});
  }
  const json j = {{"points_file", points_file},
                  {"H_ref_from_src", HomographyJson(result.H_ref_from_src)},
                  {"num_points", result.num_points},
                  {"num_inliers", result.num_inliers},
                  {"rms_px", NumberOrNull(result.rms_px)},
                  {"max_px", NumberOrNull(result.max_px)},
                  {"warnings", result.warnings},
                  {"points", pts}};
  WriteTextAtomically(path, j.dump(1) + "\n");
}

Homography ReadCoarseHomography(const std::string& path) {
  std::ifstream in(path);
  Require(in.good(), path, ": cannot open");
  json j;
  try {
    in >> j;
  } catch (const json::exception& e) {
    Fail(path, ": not valid JSON (", e.what(), ")");
  }
  Require(j.contains("H_ref_from_src"), path, ": no H_ref_from_src (write it with `mapglue annotate coarse`)");
  const Homography h = HomographyFromJson(j["H_ref_from_src"], path);
  Require(IsFinite(h), path, ": H_ref_from_src is not finite or not invertible");
  return h;
}

}  // namespace mapglue
