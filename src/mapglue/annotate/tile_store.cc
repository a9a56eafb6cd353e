#include "mapglue/annotate/tile_store.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>

#include "mapglue/align/structure.h"
#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/json_util.h"
#include "mapglue/data/ground_truth_file.h"
#include "mapglue/io/image.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace mapglue {
namespace {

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
    j["refine"] = {{"method", t.refine_method},
                   {"iterations", t.refine_iterations},
                   {"samples", t.refine_samples},
                   {"score_before", t.refine_score_before},
                   {"score_after", t.refine_score_after},
                   {"matches", t.refine_matches},
                   {"inliers", t.refine_inliers},
                   {"residual_rms_px", NumberOrNull(t.refine_rms_px)},
                   {"last_update_px", NumberOrNull(t.refine_last_update_px)},
                   {"shift_from_coarse_px", NumberOrNull(t.refine_shift_px)}};
  if (t.validated)
    j["validate"] = {{"method", t.refine_method},
                     {"score", t.score},
                     {"psr", NumberOrNull(t.psr)},
                     {"sidelobe_max", t.sidelobe_max},
                     {"offset_px", NumberOrNull(t.offset_px)},
                     {"log10_nfa", NumberOrNull(t.log10_nfa)},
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
    t.H_coarse = HomographyFromJson(j.at("H_coarse"), where);
    t.H = HomographyFromJson(j.at("H_R_from_L"), where);
    if (j.contains("refine")) {
      const json& r = j["refine"];
      t.refined = true;
      t.refine_method = r.value("method", "patches");  // records before the dense method were patches
      t.refine_iterations = r.at("iterations").get<int>();
      t.refine_samples = r.value("samples", 0);
      t.refine_score_before = NumberFrom(r, "score_before");
      t.refine_score_after = NumberFrom(r, "score_after");
      t.refine_matches = r.at("matches").get<int>();
      t.refine_inliers = r.at("inliers").get<int>();
      t.refine_rms_px = NumberFrom(r, "residual_rms_px");
      t.refine_last_update_px = NumberFrom(r, "last_update_px");
      t.refine_shift_px = NumberFrom(r, "shift_from_coarse_px");
    }
    if (j.contains("validate")) {
      const json& v = j["validate"];
      t.validated = true;
      t.refine_method = v.value("method", t.refine_method);
      t.score = NumberFrom(v, "score");
      t.psr = NumberFrom(v, "psr");
      t.sidelobe_max = NumberFrom(v, "sidelobe_max");
      t.offset_px = NumberFrom(v, "offset_px");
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

// A tile record file; throws Error naming it when it is not JSON or not a record.
TileRecord ReadRecordFile(const fs::path& p) {
  std::ifstream in(p);
  json j;
  try {
    in >> j;
  } catch (const json::exception& e) {
    Fail(p.string(), ": unreadable tile record (", e.what(), "); delete it to redo the tile");
  }
  return RecordFromJson(j, p.string());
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

}  // namespace

std::string StageName(AnnotateStage stage) {
  switch (stage) {
    case AnnotateStage::kTiled: return "tiled";
    case AnnotateStage::kRefined: return "refined";
    case AnnotateStage::kValidated: return "validated";
  }
  return "?";
}

void TileCounts::Add(const TileRecord& t) {
  if (t.status == "kept") ++kept;
  if (t.status == "rejected") ++rejected;
  if (t.status == "skipped_outside") ++skipped_outside;
  if (t.status == "skipped_empty") ++skipped_empty;
}

std::string SceneName(int scene) {
  return cv::format("%03d", scene);
}

bool ReadTileRecord(const std::string& out_dir, int scene, int index, TileRecord* record) {
  const fs::path p = StatePath(out_dir, scene, index);
  std::error_code ec;
  if (!fs::exists(p, ec)) return false;
  *record = ReadRecordFile(p);
  return true;
}

void WriteTileRecord(const std::string& out_dir, const TileRecord& t) {
  WriteTextAtomically(StatePath(out_dir, t.scene, t.index).string(), RecordJson(t).dump(1) + "\n");
}

bool LoadTileImages(const std::string& out_dir, TileRecord* t, cv::Mat* L, cv::Mat* R) {
  const fs::path out(out_dir);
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

void SaveTile(const std::string& out_dir, TileRecord* t, const cv::Mat& L, const cv::Mat& R, bool images_written) {
  const fs::path out(out_dir);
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
  WriteTileRecord(out_dir, *t);
}

void RecordSceneSettings(const std::string& out_dir, int scene, const TileOptions& tile, const std::string& src,
                         const std::string& ref, const cv::Size& src_size, const cv::Size& ref_size,
                         const Homography& H) {
  const fs::path out(out_dir);
  const fs::path p = out / SceneName(scene) / "annotate.json";
  const json geometry = {{"tile_size", tile.tile_size},
                         {"stride", tile.stride},
                         {"margin", tile.margin},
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
    const Homography h_old = HomographyFromJson(old.at("H_ref_from_src"), p.string());
    const double shift = CornerShift(h_old, H, src_size);
    Require(old.value("geometry", json()) == geometry && shift < 1e-6, out.string(), ": scene ", SceneName(scene),
            " was made with a different coarse homography or tile geometry (", p.string(),
            "); use another --out or --scene, or delete that scene folder to start over");
    return;
  }
  const json j = {{"src", src}, {"ref", ref}, {"H_ref_from_src", HomographyJson(H)}, {"geometry", geometry}};
  WriteTextAtomically(p.string(), j.dump(1) + "\n");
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
      records.push_back(ReadRecordFile(f.path()));
    }
  }
  std::sort(records.begin(), records.end(), [](const TileRecord& a, const TileRecord& b) {
    return a.scene != b.scene ? a.scene < b.scene : a.index < b.index;
  });
  return records;
}

void WriteAnnotateReport(const std::string& out_dir) {
  const auto records = ReadTileRecords(out_dir);
  TileCounts s;
  json tiles = json::array(), rejected = json::array();
  for (const auto& t : records) {
    s.Add(t);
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

}  // namespace mapglue
