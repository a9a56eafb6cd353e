// `mapglue register`: register images (SRC) to a georeferenced reference raster (REF) of any size;
// writes georef.tif, gcps.vrt, gcps.points, overlay.png, matches.png and report.json per source.
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>

#include "cli_util.h"
#include "commands.h"
#include "mapglue/core/error.h"
#include "mapglue/core/progress.h"
#include "mapglue/core/text.h"
#include "mapglue/core/timer.h"
#include "mapglue/register/batch.h"
#include "mapglue/register/register.h"

namespace mapglue::cli {
namespace {

namespace fs = std::filesystem;

// "1,2,0.5": the scales as --scales takes them.
std::string ScalesText(const std::vector<double>& scales) {
  std::ostringstream s;
  for (size_t i = 0; i < scales.size(); ++i) s << (i ? "," : "") << scales[i];
  return scales.empty() ? "none" : s.str();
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
    const Georeference ref_geo = CheckRegisterReference(ref_);
    SourceOutputs outputs;
    outputs.files = ResolveRegisterOutputs(outputs_, ref_geo.valid(), ref_);
    outputs.draw_outliers = flags_.draw_outliers;
    if (!ref_geo.valid())
      std::cout << "register: " << ref_ << " has no georeferencing: working in REF pixels"
                << " (georef.tif and gcps.vrt are not written; gcps.points holds REF pixel coordinates)\n";

    Registrar registrar(match_, options_);
    const std::vector<std::string> dirs = RegisterOutputDirs(out_, sources_);
    std::vector<SummaryRow> summary;
    int failed = 0, skipped = 0;
    Progress bar("register", static_cast<int64_t>(sources_.size()));
    for (size_t i = 0; i < sources_.size(); ++i) {
      const std::string& src = sources_[i];
      const std::string& dir = dirs[i];
      nlohmann::json report = force_ ? nullptr : PreviousRegistration(dir, src, ref_);
      if (!report.is_null()) {
        ++skipped;
        std::cout << "register: " << src << ": done before (" << (fs::path(dir) / "report.json").string()
                  << "), skipped\n";
      } else {
        report = RegisterOne(registrar, src, dir, outputs);
      }
      failed += !report.value("success", false);
      summary.push_back({src, dir, report});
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
    if (sources_.size() > 1) WriteRegisterSummary(out_, summary);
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

  // Registers one source and writes its files (RegisterSource), telling how it went; returns the report.
  nlohmann::json RegisterOne(Registrar& registrar, const std::string& src, const std::string& dir,
                             const SourceOutputs& outputs) {
    std::unique_ptr<Progress> tiles;
    const SourceRegistration r = RegisterSource(registrar, src, ref_, dir, outputs,
                                                [&](const std::string& stage, int done, int count) {
                                                  if (stage != "tiles") return;
                                                  if (!tiles) tiles = std::make_unique<Progress>("tiles", count);
                                                  if (done > 0) tiles->Advance(1);
                                                });
    if (tiles) tiles->Finish();
    for (const auto& w : r.warnings) std::cerr << "mapglue: warning: " << w << "\n";
    const nlohmann::json& report = r.report;
    if (r.raised)
      std::cerr << "mapglue: error: " << report.value("failure", "") << "\n";
    else if (!report.value("success", false))
      std::cerr << "mapglue: error: " << src << ": registration failed: " << report.value("failure", "") << "\n";
    else
      std::cout << "register: " << src << ": " << report.value("num_inliers", 0) << " of "
                << report.value("num_points", 0) << " control points, RMS " << report.value("rms_px", 0.0)
                << " REF px"
                << (report.contains("rms_map") ? ", " + std::to_string(report["rms_map"].get<double>()) + " map units"
                                               : std::string())
                << ", " << report["seconds"].value("total", 0.0) << " s\n";
    return report;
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
