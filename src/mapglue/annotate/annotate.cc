#include "mapglue/annotate/annotate.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/json_util.h"
#include "mapglue/core/progress.h"
#include "mapglue/io/image.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace mapglue {
namespace {

Homography MatrixFromJson(const json& j, const std::string& where) {
  Require(j.is_array() && j.size() == 3, where, ": expected a 3x3 matrix (3 rows of 3 numbers)");
  Homography h;
  for (int r = 0; r < 3; ++r) {
    Require(j[r].is_array() && j[r].size() == 3, where, ": expected a 3x3 matrix (3 rows of 3 numbers)");
    for (int c = 0; c < 3; ++c) {
      Require(j[r][c].is_number(), where, ": matrix entry (", r, ", ", c, ") is not a number");
      h(r, c) = j[r][c].get<double>();
    }
  }
  return h;
}

json RectJson(const cv::Rect& r) {
  return {r.x, r.y, r.width, r.height};
}
cv::Rect RectFromJson(const json& j) {
  if (!j.is_array() || j.size() != 4) return {};
  return {j[0].get<int>(), j[1].get<int>(), j[2].get<int>(), j[3].get<int>()};
}

double NumberFrom(const json& j, const char* key, double fallback = 0) {
  if (!j.contains(key) || j[key].is_null()) return j.contains(key) ? std::numeric_limits<double>::infinity() : fallback;
  return j[key].get<double>();
}

AnnotateStage StageFromName(const std::string& s, const std::string& where) {
  if (s == "tiled") return AnnotateStage::kTiled;
  if (s == "refined") return AnnotateStage::kRefined;
  if (s == "validated") return AnnotateStage::kValidated;
  Fail(where, ": unknown stage '", s, "'");
}

json RecordJson(const TileRecord& t) {
  json j = {{"scene", t.scene},
            {"index", t.index},
            {"row", t.row},
            {"col", t.col},
            {"status", t.status},
            {"stage", StageName(t.stage)},
            {"reason", t.reason},
            {"folder", t.folder},
            {"src_rect", RectJson(t.src_rect)},
            {"ref_rect", RectJson(t.ref_rect)},
            {"empty_fraction", {t.empty_src, t.empty_ref}},
            {"H_coarse", HomographyJson(t.H_coarse)},
            {"H_R_from_L", HomographyJson(t.H)}};
  if (t.refined)
    j["refine"] = {{"iterations", t.refine_iterations},
                   {"matches", t.refine_matches},
                   {"inliers", t.refine_inliers},
                   {"residual_rms_px", NumberOrNull(t.refine_rms_px)},
                   {"last_update_px", NumberOrNull(t.refine_last_update_px)},
                   {"shift_from_coarse_px", NumberOrNull(t.refine_shift_px)}};
  if (t.validated)
    j["validate"] = {{"log10_nfa", NumberOrNull(t.log10_nfa)},
                     {"patches", t.nfa_n},
                     {"group", t.nfa_k},
                     {"epsilon_px", NumberOrNull(t.nfa_epsilon_px)},
                     {"drift_px", NumberOrNull(t.drift_px)}};
  return j;
}

TileRecord RecordFromJson(const json& j, const std::string& where) {
  try {
    TileRecord t;
    t.scene = j.at("scene").get<int>();
    t.index = j.at("index").get<int>();
    t.row = j.at("row").get<int>();
    t.col = j.at("col").get<int>();
    t.status = j.at("status").get<std::string>();
    t.stage = StageFromName(j.at("stage").get<std::string>(), where);
    t.reason = j.value("reason", "");
    t.folder = j.value("folder", "");
    t.src_rect = RectFromJson(j.at("src_rect"));
    t.ref_rect = RectFromJson(j.at("ref_rect"));
    t.empty_src = j.at("empty_fraction").at(0).get<double>();
    t.empty_ref = j.at("empty_fraction").at(1).get<double>();
    t.H_coarse = MatrixFromJson(j.at("H_coarse"), where);
    t.H = MatrixFromJson(j.at("H_R_from_L"), where);
    if (j.contains("refine")) {
      const json& r = j["refine"];
      t.refined = true;
      t.refine_iterations = r.at("iterations").get<int>();
      t.refine_matches = r.at("matches").get<int>();
      t.refine_inliers = r.at("inliers").get<int>();
      t.refine_rms_px = NumberFrom(r, "residual_rms_px");
      t.refine_last_update_px = NumberFrom(r, "last_update_px");
      t.refine_shift_px = NumberFrom(r, "shift_from_coarse_px");
    }
    if (j.contains("validate")) {
      const json& v = j["validate"];
      t.validated = true;
      t.log10_nfa = NumberFrom(v, "log10_nfa");
      t.nfa_n = v.at("patches").get<int>();
      t.nfa_k = v.at("group").get<int>();
      t.nfa_epsilon_px = NumberFrom(v, "epsilon_px");
      t.drift_px = NumberFrom(v, "drift_px");
    }
    return t;
  } catch (const json::exception& e) {
    Fail(where, ": malformed tile record (", e.what(), ")");
  }
}

std::string SceneName(int scene) {
  return cv::format("%03d", scene);
}

fs::path StatePath(const fs::path& out, int scene, int index) {
  return out / SceneName(scene) / ".state" / (std::to_string(index) + ".json");
}

std::string KeptFolder(int scene, int index) {
  return SceneName(scene) + "/" + std::to_string(index);
}
std::string RejectedFolder(int scene, int index) {
  return "rejected/" + KeptFolder(scene, index);
}

bool ReadRecord(const fs::path& out, int scene, int index, TileRecord* record) {
  const fs::path p = StatePath(out, scene, index);
  std::error_code ec;
  if (!fs::exists(p, ec)) return false;
  std::ifstream in(p);
  json j;
  try {
    in >> j;
  } catch (const json::exception& e) {
    Fail(p.string(), ": unreadable tile record (", e.what(), "); delete it to redo the tile");
  }
  *record = RecordFromJson(j, p.string());
  return true;
}

void WriteRecord(const fs::path& out, const TileRecord& t) {
  WriteTextAtomically(StatePath(out, t.scene, t.index).string(), RecordJson(t).dump(1) + "\n");
}

void WriteHomographyText(const std::string& path, const Homography& h) {
  std::ostringstream os;
  os << std::setprecision(15);
  for (int r = 0; r < 3; ++r) os << h(r, 0) << " " << h(r, 1) << " " << h(r, 2) << "\n";
  WriteTextAtomically(path, os.str());
}

// The tile's L and R from its folder (kept or rejected).
bool LoadTile(const fs::path& out, TileRecord* t, cv::Mat* L, cv::Mat* R) {
  for (const std::string& folder : {t->folder, KeptFolder(t->scene, t->index), RejectedFolder(t->scene, t->index)}) {
    if (folder.empty()) continue;
    const fs::path dir = out / folder;
    std::error_code ec;
    if (!fs::exists(dir / "L.png", ec) || !fs::exists(dir / "R.png", ec)) continue;
    *L = LoadImage((dir / "L.png").string()).rgb;
    *R = LoadImage((dir / "R.png").string()).rgb;
    t->folder = folder;
    return true;
  }
  return false;
}

// Refines and/or validates up to `stage`, then writes the tile's files and, last, its record.
void AdvanceTile(const fs::path& out, TileRecord* t, const cv::Mat& L, const cv::Mat& R, bool images_written,
                 const AnnotateOptions& options, AnnotateStage stage) {
  if (t->stage < AnnotateStage::kRefined && stage >= AnnotateStage::kRefined && t->status != "rejected") {
    const RefineResult r = RefineTile(L, R, t->H, options.refine);
    t->refined = true;
    t->refine_iterations = r.iterations;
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
  const std::string folder =
      t->status == "rejected" ? RejectedFolder(t->scene, t->index) : KeptFolder(t->scene, t->index);
  const fs::path dir = out / folder;
  if (images_written && !t->folder.empty() && t->folder != folder) {
    std::error_code ec;
    fs::create_directories(dir.parent_path(), ec);
    fs::remove_all(dir, ec);
    fs::rename(out / t->folder, dir, ec);
    Require(!ec, "cannot move ", (out / t->folder).string(), " to ", dir.string(), ": ", ec.message());
  } else if (!images_written) {
    SaveImage((dir / "L.png").string(), L);
    SaveImage((dir / "R.png").string(), R);
  }
  t->folder = folder;
  WriteHomographyText((dir / "H_R_from_L.txt").string(), t->H);
  WriteRecord(out, *t);
}

void Count(const TileRecord& t, AnnotateSummary* s) {
  if (t.status == "kept") ++s->kept;
  if (t.status == "rejected") ++s->rejected;
  if (t.status == "skipped_outside") ++s->skipped_outside;
  if (t.status == "skipped_empty") ++s->skipped_empty;
}

std::string ProgressStatus(const AnnotateSummary& s) {
  return detail::Concat("kept ", s.kept, ", rejected ", s.rejected, ", skipped ", s.skipped_outside + s.skipped_empty);
}

// Records (or checks) what the scene was made from, so a resumed run cannot mix two setups.
void CheckSceneSettings(const fs::path& out, const AnnotateOptions& options, const std::string& src,
                        const std::string& ref, const cv::Size& src_size, const cv::Size& ref_size,
                        const Homography& H) {
  const fs::path p = out / SceneName(options.scene) / "annotate.json";
  const json geometry = {{"tile_size", options.tile.tile_size},
                         {"stride", options.tile.stride},
                         {"margin", options.tile.margin},
                         {"src_size", {src_size.width, src_size.height}},
                         {"ref_size", {ref_size.width, ref_size.height}}};
  std::error_code ec;
  if (fs::exists(p, ec)) {
    json old;
    try {
      std::ifstream in(p);
      in >> old;
    } catch (const json::exception& e) {
      Fail(p.string(), ": unreadable (", e.what(), ")");
    }
    const Homography h_old = MatrixFromJson(old.at("H_ref_from_src"), p.string());
    const double shift = CornerShift(h_old, H, src_size);
    Require(old.value("geometry", json()) == geometry && shift < 1e-6, out.string(), ": scene ",
            SceneName(options.scene), " was made with a different coarse homography or tile geometry (", p.string(),
            "); use another --out or --scene, or delete that scene folder to start over");
    return;
  }
  const json j = {{"src", src}, {"ref", ref}, {"H_ref_from_src", HomographyJson(H)}, {"geometry", geometry}};
  WriteTextAtomically(p.string(), j.dump(1) + "\n");
}

}  // namespace

std::string StageName(AnnotateStage stage) {
  switch (stage) {
    case AnnotateStage::kTiled: return "tiled";
    case AnnotateStage::kRefined: return "refined";
    case AnnotateStage::kValidated: return "validated";
  }
  return "?";
}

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
  const fs::path out(out_dir);
  const RasterReader src(src_path), ref(ref_path);
  CheckSceneSettings(out, options, src_path, ref_path, src.size(), ref.size(), H_ref_from_src);
  const auto plans = PlanTiles(src.size(), ref.size(), H_ref_from_src, options.tile);
  AnnotateSummary s;
  s.tiles = static_cast<int>(plans.size());
  std::unique_ptr<Progress> progress;
  if (options.progress) progress = std::make_unique<Progress>("annotate " + SceneName(options.scene), s.tiles);
  for (const auto& plan : plans) {
    TileRecord t;
    const bool have = ReadRecord(out, options.scene, plan.index, &t);
    cv::Mat L, R;
    bool images_written = false;
    if (have && (t.status.rfind("skipped", 0) == 0 || t.stage >= stage)) {
      ++s.resumed;
    } else {
      ++s.processed;
      if (have && LoadTile(out, &t, &L, &R)) {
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
        WriteRecord(out, t);
      } else {
        AdvanceTile(out, &t, L, R, images_written, options, stage);
      }
    }
    Count(t, &s);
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
  const fs::path out(out_dir);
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
      Require(LoadTile(out, &t, &L, &R), "tile ", SceneName(t.scene), "/", t.index, ": L.png / R.png not found under ",
              out_dir, " (", t.folder, ")");
      AdvanceTile(out, &t, L, R, true, options, stage);
    }
    Count(t, &s);
    if (progress) progress->Advance(1, ProgressStatus(s));
  }
  if (progress) progress->Finish(ProgressStatus(s));
  s.records = records;
  WriteAnnotateReport(out_dir);
  return s;
}

std::vector<TileRecord> ReadTileRecords(const std::string& out_dir) {
  std::vector<TileRecord> records;
  std::error_code ec;
  for (fs::directory_iterator it(out_dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (!it->is_directory() || name.size() != 3 || !std::all_of(name.begin(), name.end(), ::isdigit)) continue;
    const fs::path state = it->path() / ".state";
    if (!fs::is_directory(state)) continue;
    for (const auto& f : fs::directory_iterator(state)) {
      if (f.path().extension() != ".json") continue;
      std::ifstream in(f.path());
      json j;
      try {
        in >> j;
      } catch (const json::exception& e) {
        Fail(f.path().string(), ": unreadable tile record (", e.what(), "); delete it to redo the tile");
      }
      records.push_back(RecordFromJson(j, f.path().string()));
    }
  }
  std::sort(records.begin(), records.end(), [](const TileRecord& a, const TileRecord& b) {
    return a.scene != b.scene ? a.scene < b.scene : a.index < b.index;
  });
  return records;
}

void WriteAnnotateReport(const std::string& out_dir) {
  const auto records = ReadTileRecords(out_dir);
  AnnotateSummary s;
  json tiles = json::array(), rejected = json::array();
  for (const auto& t : records) {
    Count(t, &s);
    tiles.push_back(RecordJson(t));
    if (t.status == "rejected")
      rejected.push_back({{"tile", KeptFolder(t.scene, t.index)}, {"folder", t.folder}, {"reason", t.reason}});
  }
  const json report = {{"summary",
                        {{"tiles", records.size()},
                         {"kept", s.kept},
                         {"rejected", s.rejected},
                         {"skipped_outside", s.skipped_outside},
                         {"skipped_empty", s.skipped_empty}}},
                       {"rejected", rejected},
                       {"tiles", tiles}};
  WriteTextAtomically((fs::path(out_dir) / "report.json").string(), report.dump(1) + "\n");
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
  const json j = {{"points_file", points_file},      {"H_ref_from_src", HomographyJson(result.H_ref_from_src)},
                  {"num_points", result.num_points}, {"num_inliers", result.num_inliers},
                  {"rms_px", NumberOrNull(result.rms_px)}, {"max_px", NumberOrNull(result.max_px)},
                  {"warnings", result.warnings},     {"points", pts}};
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
  const Homography h = MatrixFromJson(j["H_ref_from_src"], path);
  Require(IsFinite(h), path, ": H_ref_from_src is not finite or not invertible");
  return h;
}

}  // namespace mapglue
