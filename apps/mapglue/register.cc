// `mapglue register`: register images (SRC) to a georeferenced reference raster (REF) of any size;
// writes georef.tif, gcps.vrt, gcps.points, overlay.png, matches.png and report.json per source.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <set>
#include <sstream>

#include "cli_util.h"
#include "commands.h"
#include "mapglue/annotate/coarse.h"
#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/progress.h"
#include "mapglue/core/text.h"
#include "mapglue/core/timer.h"
#include "mapglue/io/raster.h"
#include "mapglue/register/georef_output.h"
#include "mapglue/register/register.h"
#include "mapglue/viz/draw.h"

namespace mapglue::cli {
namespace {

namespace fs = std::filesystem;

const std::vector<std::string> kOutputs = {"georef.tif", "gcps.vrt", "gcps.points", "overlay.png", "matches.png"};
const std::set<std::string> kGeorefOutputs = {"georef.tif", "gcps.vrt"};

// True when DIR/report.json says an earlier run registered `src` against `ref` successfully.
bool AlreadyDone(const fs::path& dir, const std::string& src, const std::string& ref) {
  std::ifstream in(dir / "report.json");
  if (!in) return false;
  try {
    const nlohmann::json j = nlohmann::json::parse(in);
    return j.value("success", false) && j.value("src", "") == src && j.value("ref", "") == ref;
  } catch (const nlohmann::json::exception&) {
    return false;
  }
}

// "1,2,0.5": the scales as --scales takes them.
std::string ScalesText(const std::vector<double>& scales) {
  std::ostringstream s;
  for (size_t i = 0; i < scales.size(); ++i) s << (i ? "," : "") << scales[i];
  return scales.empty() ? "none" : s.str();
}

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c == '\n' ? ' ' : c);
  return q + "\"";
}

class RegisterCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override {
    CLI::App* sub = app.add_subcommand(
        "register", "Register images to a georeferenced reference raster (GeoTIFF, VRT, QGIS points, report)");
    sub->add_option("src", sources_, "Images to register (any size; 8/16-bit; 1/3/4 bands)");
    sub->add_option("--list", list_, "A file with one SRC path per line (# comments and blank lines skipped)");
    sub->add_option("--ref", ref_, "Reference raster (GeoTIFF, or any GDAL raster; a world file counts)")->required();
    sub->add_option("--out", out_, "Output folder (one subfolder per SRC stem when there are several)")->required();
    sub->add_option("--method", match_.method, "fastmapglue, mapglue, sift, ...; several joined by '+'")
        ->capture_default_str();
    sub->add_option("--model", match_.model.weights, "Model file (default: the installed weights of --method)");
    sub->add_option("--semantic", match_.model.semantic_weights, "MobileSAM image encoder, for the semantic models");
    sub->add_option("--max-keypoints", match_.model.max_keypoints)->capture_default_str();
    sub->add_option("--device", match_.model.device, "cpu or cuda")->capture_default_str();
    sub->add_option("--precision", match_.model.precision, "Matcher arithmetic: auto, fp32 or bf16")
        ->capture_default_str();
    flags_.Add(sub, &match_);
    sub->add_option("--transform", options_.transform, "Global model: homography, affine, poly2 or poly3")
        ->check(CLI::IsMember(GcpTransformNames()))
        ->capture_default_str();
    sub->add_option("--search-margin", options_.search_margin,
                    "When SRC is roughly georeferenced, search REF within its footprint widened by this many REF px "
                    "(< 0: a quarter of the footprint, at least 256)")
        ->capture_default_str();
    sub->add_option("--georef-scale-tolerance", options_.georef_scale_tolerance,
                    "With both georeferenced: refuse a coarse match whose scale is off theirs by more than this "
                    "factor (0: no check)")
        ->capture_default_str();
    sub->add_option("--coarse-side", options_.coarse_side, "Longer side of both images for the coarse match")
        ->capture_default_str();
    sub->add_option("--coarse-levels", options_.coarse_levels,
                    "When the first coarse match fails and the scale is known: finer levels to search, in REF windows")
        ->capture_default_str();
    sub->add_option("--coarse-windows", options_.coarse_windows, "At most this many REF windows per coarse level")
        ->capture_default_str();
    sub->add_option("--scales", scales_,
                    "When SRC's scale is unknown and the first coarse match fails: relative scales (REF px per SRC "
                    "px) to search, comma-separated; none: no scale search")
        ->capture_default_str();
    sub->add_option("--cache", options_.cache_dir,
                    "Keep REF's features per window in this folder for later runs (within a run they are always "
                    "reused across sources)");
    sub->add_option("--fine", fine_, "Fine stage on full-resolution tiles: on or off")
        ->check(CLI::IsMember({"on", "off"}))
        ->capture_default_str();
    sub->add_option("--tile-size", options_.tile_size,
                    "Fine tiles' side: cells of a fixed grid over REF, px at the matching resolution")
        ->capture_default_str();
    sub->add_option("--max-tiles", options_.max_tiles, "At most this many fine tiles (spread over SRC's footprint)")
        ->capture_default_str();
    sub->add_option("--min-tile-cover", options_.min_tile_cover,
                    "A grid cell is a fine tile when SRC covers at least this fraction of it (matched on that part)")
        ->capture_default_str();
    sub->add_option("--tile-margin", options_.tile_margin,
                    "SRC is read around a tile's predicted footprint with this margin (px)")
        ->capture_default_str();
    sub->add_option("--max-tile-shift", options_.max_tile_shift,
                    "Reject a tile whose correction moves a corner by more than this (px)")
        ->capture_default_str();
    sub->add_option("--grid", options_.grid, "Control points per tile: a GRID x GRID lattice")->capture_default_str();
    sub->add_option("--gcp-threshold", options_.gcp_threshold,
                    "Inlier threshold of the global fit, REF px (0: 3 px of the matching resolution)")
        ->capture_default_str();
    sub->add_option("--gdal-cache-mb", options_.gdal_cache_mb, "GDAL's block cache (MiB) for the windowed reads")
        ->capture_default_str();
    sub->add_option("--outputs", outputs_,
                    "Comma-separated subset of georef.tif,gcps.vrt,gcps.points,overlay.png,matches.png (report.json "
                    "is always written); auto: all, less the georeferenced ones when REF has no georeferencing")
        ->capture_default_str();
    sub->add_flag("--force", force_, "Redo sources whose report.json already says success");
    return sub;
  }

  int Run() override {
    Stopwatch total;
    ReadList();
    Require(!sources_.empty(), "register: no SRC given (pass image paths or --list FILE)");
    Require(!out_.empty(), "--out: an output folder is required");
    options_.fine = fine_ == "on";
    ParseScales();
    options_.Check();
    flags_.Apply(&match_);
    // REF first: every source needs it.
    Require(fs::exists(ref_), ref_, ": no such file");
    RasterSize(ref_);  // throws naming REF when GDAL cannot read it
    const Georeference ref_geo = ReadGeoreference(ref_);
    const std::set<std::string> wanted = Wanted(ref_geo.valid());
    if (!ref_geo.valid())
      std::cout << "register: " << ref_ << " has no georeferencing: working in REF pixels"
                << " (georef.tif and gcps.vrt are not written; gcps.points holds REF pixel coordinates)\n";

    Registrar registrar(match_, options_);
    const std::vector<fs::path> dirs = OutputDirs();
    std::ostringstream summary;
    summary << "src,out,success,inliers,rms_px,rms_map,seconds,reason\n";
    int failed = 0, skipped = 0;
    Progress bar("register", static_cast<int64_t>(sources_.size()));
    for (size_t i = 0; i < sources_.size(); ++i) {
      const std::string& src = sources_[i];
      const fs::path& dir = dirs[i];
      nlohmann::json report;
      if (!force_ && AlreadyDone(dir, src, ref_)) {
        std::ifstream in(dir / "report.json");
        report = nlohmann::json::parse(in);
        ++skipped;
        std::cout << "register: " << src << ": done before (" << (dir / "report.json").string() << "), skipped\n";
      } else {
        report = RegisterOne(registrar, src, dir, wanted);
      }
      const bool ok = report.value("success", false);
      failed += !ok;
      summary << CsvField(src) << "," << CsvField(dir.string()) << "," << (ok ? 1 : 0) << ","
              << report.value("num_inliers", 0) << "," << report.value("rms_px", 0.0) << ","
              << (report.contains("rms_map") ? std::to_string(report["rms_map"].get<double>()) : "") << ","
              << (report.contains("seconds") ? report["seconds"].value("total", 0.0) : 0.0) << ","
              << CsvField(report.value("failure", "")) << "\n";
      bar.Advance(1, fs::path(src).filename().string());
    }
    bar.Finish();
    const FeatureCacheStats& cached = registrar.ref_feature_stats();
    std::cout << "register: REF features (a set per window and ensemble member run): " << cached.computed
              << " extracted, " << cached.memory_hits << " reused"
              << (options_.cache_dir.empty()
                      ? std::string()
                      : ", " + std::to_string(cached.disk_hits) + " read from " + options_.cache_dir)
              << "\n";
    if (sources_.size() > 1) WriteTextAtomically((fs::path(out_) / "summary.csv").string(), summary.str());
    std::cout << "register: " << sources_.size() - failed << " of " << sources_.size() << " registered"
              << (skipped ? " (" + std::to_string(skipped) + " done before)" : "") << ", " << total.seconds()
              << " s; wrote " << out_ << "\n";
    return failed ? 1 : 0;
  }

 private:
  void ReadList() {
    if (list_.empty()) return;
    std::ifstream in(list_);
    Require(in.good(), list_, ": cannot open the list file");
    std::string line;
    while (std::getline(in, line)) {
      const std::string t = Trim(line);
      if (!t.empty() && t[0] != '#') sources_.push_back(t);
    }
  }

  void ParseScales() {
    options_.scales.clear();
    if (Trim(scales_) == "none") return;
    for (const std::string& part : Split(scales_, ',')) {
      double v = 0;
      Require(ParseDouble(Trim(part), &v), "--scales: '", Trim(part),
              "' is not a number (expected e.g. 1,2,0.5 or none)");
      options_.scales.push_back(v);
    }
  }

  std::set<std::string> Wanted(bool georeferenced) const {
    std::set<std::string> wanted;
    if (outputs_ == "auto") {
      for (const auto& o : kOutputs)
        if (georeferenced || !kGeorefOutputs.count(o)) wanted.insert(o);
      return wanted;
    }
    std::stringstream list(outputs_);
    std::string o;
    while (std::getline(list, o, ',')) {
      o = Trim(o);
      if (o.empty() || o == "report.json") continue;  // always written
      Require(std::find(kOutputs.begin(), kOutputs.end(), o) != kOutputs.end(), "--outputs: unknown output '", o,
              "' (expected georef.tif, gcps.vrt, gcps.points, overlay.png, matches.png or auto)");
      Require(georeferenced || !kGeorefOutputs.count(o), "--outputs: ", o, " needs a georeferenced REF, but ", ref_,
              " has no geotransform (no GeoTIFF tags or world file); register still works in REF pixels without ",
              o);
      wanted.insert(o);
    }
    return wanted;
  }

  // DIR, or DIR/<stem> per source when there are several (a repeated stem gets _2, _3, ...).
  std::vector<fs::path> OutputDirs() const {
    std::vector<fs::path> dirs;
    if (sources_.size() == 1) return {fs::path(out_)};
    std::map<std::string, int> seen;
    for (const auto& s : sources_) {
      std::string stem = fs::path(s).stem().string();
      if (stem.empty()) stem = "src";
      const int k = ++seen[stem];
      dirs.push_back(fs::path(out_) / (k == 1 ? stem : stem + "_" + std::to_string(k)));
    }
    return dirs;
  }

  // Registers one source and writes its outputs (report.json last); returns the report.
  nlohmann::json RegisterOne(Registrar& registrar, const std::string& src, const fs::path& dir,
                             const std::set<std::string>& wanted) {
    fs::create_directories(dir);
    fs::remove(dir / "report.json");
    nlohmann::json report;
    try {
      std::unique_ptr<Progress> tiles;
      RegisterResult r = registrar.Register(src, ref_, [&](const std::string& stage, int done, int count) {
        if (stage != "tiles") return;
        if (!tiles) tiles = std::make_unique<Progress>("tiles", count);
        if (done > 0) tiles->Advance(1);
      });
      if (tiles) tiles->Finish();
      for (const auto& w : r.warnings) std::cerr << "mapglue: warning: " << w << "\n";
      WriteOutputs(r, dir, wanted);
      report = RegisterReportJson(r);
      if (r.success)
        std::cout << "register: " << src << ": " << r.fit.num_inliers << " of " << r.points.size()
                  << " control points, RMS " << report["rms_px"].get<double>() << " REF px"
                  << (report.contains("rms_map") ? ", " + std::to_string(report["rms_map"].get<double>()) + " map units"
                                                 : std::string())
                  << ", " << r.seconds.total << " s\n";
      else
        std::cerr << "mapglue: error: " << src << ": registration failed: " << r.failure << "\n";
    } catch (const std::exception& e) {  // Error, and anything else: one source does not stop the batch
      std::cerr << "mapglue: error: " << e.what() << "\n";
      report = {{"src", src}, {"ref", ref_}, {"success", false}, {"failure", e.what()}};
    }
    WriteTextAtomically((dir / "report.json").string(), report.dump(2) + "\n");
    return report;
  }

  void WriteOutputs(const RegisterResult& r, const fs::path& dir, const std::set<std::string>& wanted) const {
    const MatchResult& c = r.coarse;
    if (wanted.count("matches.png") && !c.matched0.rgb.empty())
      SaveImage((dir / "matches.png").string(),
                DrawMatches(c.matched0.rgb, c.matched1.rgb, c.registration.points0, c.registration.points1,
                            c.registration.homography.inliers, flags_.draw_outliers));
    if (!r.success) return;
    std::vector<cv::Point2d> src_points, ref_points, residuals;
    std::vector<ControlPoint> control;
    for (const auto& p : r.points) {
      if (!p.inlier) continue;
      src_points.push_back(p.src);
      ref_points.push_back(p.ref);
      residuals.push_back(p.residual);
      control.push_back({p.src, p.ref, 0});
    }
    if (wanted.count("overlay.png")) {
      const Homography h = c.matched1.from_original * r.fit.model.Approximation() * Invert(c.matched0.from_original);
      SaveImage((dir / "overlay.png").string(), CheckerboardOverlay(c.matched0.rgb, c.matched1.rgb, h));
    }
    if (wanted.count("gcps.points"))
      WriteTextAtomically((dir / "gcps.points").string(),
                          QgisPointsText(control, r.ref_georef.geotransform, r.ref_georef.wkt, residuals));
    if (wanted.count("gcps.vrt")) WriteGcpVrt(r.src, src_points, ref_points, r.ref_georef, (dir / "gcps.vrt").string());
    if (wanted.count("georef.tif")) WriteGeorefTiff(r.src, r.fit.model, r.ref_georef, (dir / "georef.tif").string());
  }

  std::vector<std::string> sources_;
  std::string list_, ref_, out_, fine_ = "on", outputs_ = "auto", scales_ = ScalesText(RegisterOptions{}.scales);
  bool force_ = false;
  MatchOptions match_;
  RegisterOptions options_;
  RegistrationFlags flags_;
};

}  // namespace

std::unique_ptr<Command> MakeRegisterCommand() { return std::make_unique<RegisterCommand>(); }

}  // namespace mapglue::cli
