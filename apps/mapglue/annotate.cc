// `mapglue annotate`: build a MapData-style dataset from a large source/reference pair (paper
// III.B): coarse H from control points, tiling, refinement, a-contrario validation.
#include "mapglue/annotate/annotate.h"

#include <filesystem>
#include <iostream>

#include "commands.h"
#include "mapglue/core/error.h"
#include "mapglue/io/raster.h"

namespace mapglue::cli {
namespace {

class AnnotateCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override {
    CLI::App* sub = app.add_subcommand("annotate",
                                       "Build a MapData dataset (L/R tiles + H_R_from_L.txt) from a large "
                                       "image pair: coarse, tile, refine, validate, or all with run");
    sub->require_subcommand(1);

    coarse_ = sub->add_subcommand("coarse",
                                  "Homography from control points (CSV x_src,y_src,x_ref,y_ref or QGIS "
                                  ".points), refused unless the inliers' RMS error is within --max-rms");
    AddPointOptions(coarse_, true);
    coarse_->add_option("--out", out_, "Output JSON: H_ref_from_src, per-point residuals")->required();

    tile_ = sub->add_subcommand("tile", "Cut matching tiles from SRC and REF with the coarse H (no refinement)");
    AddInputOptions(tile_);
    AddTileOptions(tile_);

    refine_ = sub->add_subcommand("refine", "Refine the tile homographies in DIR by template matching");
    refine_->add_option("--dir", out_, "Dataset folder written by `annotate tile`")->required();
    refine_->add_option("--scene", only_scene_, "Only this scene (default: all)");
    AddRefineOptions(refine_);
    refine_->add_flag("--quiet", quiet_, "No progress bar");

    validate_ = sub->add_subcommand("validate",
                                    "A-contrario check of every tile in DIR; rejected tiles move to "
                                    "DIR/rejected and are listed in DIR/report.json");
    validate_->add_option("--dir", out_, "Dataset folder")->required();
    validate_->add_option("--scene", only_scene_, "Only this scene (default: all)");
    AddRefineOptions(validate_);
    AddValidateOptions(validate_);
    validate_->add_flag("--quiet", quiet_, "No progress bar");

    run_ = sub->add_subcommand("run", "All stages: coarse (from --points) or --h, tile, refine, validate; resumable");
    AddInputOptions(run_);
    AddTileOptions(run_);
    AddRefineOptions(run_);
    AddValidateOptions(run_);
    return sub;
  }

  int Run() override {
    if (coarse_->parsed()) {
      RunCoarse(out_);
      return 0;
    }
    if (refine_->parsed() || validate_->parsed()) {
      options_.progress = !quiet_;
      const auto stage = refine_->parsed() ? AnnotateStage::kRefined : AnnotateStage::kValidated;
      const AnnotateSummary s = ProcessTiles(out_, only_scene_, options_, stage);
      Print(s);
      return 0;
    }
    const bool run = run_->parsed();
    options_.progress = !quiet_;
    options_.Check();
    Require(points_.empty() != h_path_.empty(), "annotate ", run ? "run" : "tile",
            ": give exactly one of --points FILE (control points) and --h H.json (from `annotate coarse`)");
    Homography H;
    if (!points_.empty()) {
      const std::string coarse_json =
          (std::filesystem::path(out_) / cv::format("%03d", options_.scene) / "coarse.json").string();
      H = RunCoarse(coarse_json);
    } else {
      H = ReadCoarseHomography(h_path_);
    }
    const AnnotateSummary s =
        AnnotateScene(src_, ref_, H, out_, options_, run ? AnnotateStage::kValidated : AnnotateStage::kTiled);
    Print(s);
    return 0;
  }

 private:
  void AddPointOptions(CLI::App* sub, bool required) {
    auto* points = sub->add_option("--points", points_,
                                   "Control points: CSV x_src,y_src,x_ref,y_ref (0-based pixels) "
                                   "or a QGIS Georeferencer .points file");
    if (required) points->required();
    sub->add_option("--max-rms", coarse_options_.max_rms_px, "Largest accepted RMS error of the inliers (px)")
        ->capture_default_str();
    sub->add_option("--outlier-px", coarse_options_.outlier_px, "Residual above which a point is an outlier (px)")
        ->capture_default_str();
    sub->add_option("--min-inlier-fraction", coarse_options_.min_inlier_fraction)->capture_default_str();
    if (required) {
      sub->add_option("--src", src_, "Source image (points outside it are reported)");
      sub->add_option("--ref", ref_, "Reference image (its geotransform converts QGIS map coordinates)");
    }
  }

  void AddInputOptions(CLI::App* sub) {
    sub->add_option("--src", src_, "Source image, cut into the L tiles (GeoTIFF read by windows)")->required();
    sub->add_option("--ref", ref_, "Reference image, cut into the R tiles")->required();
    AddPointOptions(sub, false);
    sub->add_option("--h", h_path_, "Coarse homography JSON from `annotate coarse` (instead of --points)");
    sub->add_option("--out", out_, "Output dataset folder")->required();
    sub->add_option("--scene", options_.scene, "Scene number NNN of the output folders")->capture_default_str();
    sub->add_flag("--quiet", quiet_, "No progress bar");
  }

  void AddTileOptions(CLI::App* sub) {
    sub->add_option("--tile-size", options_.tile.tile_size)->capture_default_str();
    sub->add_option("--stride", options_.tile.stride, "Grid step on the source (< tile size: overlap)")
        ->capture_default_str();
    sub->add_option("--margin", options_.tile.margin, "Source border left out (px)")->capture_default_str();
    sub->add_option("--empty-level", options_.tile.empty_level, "Pixels with all channels <= this are empty (nodata)")
        ->capture_default_str();
    sub->add_option("--max-empty", options_.tile.max_empty_fraction, "Skip tiles with more empty pixels than this")
        ->capture_default_str();
  }

  void AddRefineOptions(CLI::App* sub) {
    sub->add_option_function<std::string>(
           "--refine-method", [this](const std::string& m) { options_.refine.method = ParseRefineMethod(m); },
           "dense (align all of the tile's structure; default) or patches (template-match a grid of patches); "
           "validation tests the same way")
        ->check(CLI::IsMember({"dense", "patches"}));
    sub->add_option("--patch-size", options_.refine.patch_size, "patches: template side (px)")->capture_default_str();
    sub->add_option("--patch-step", options_.refine.patch_step, "patches: grid step (px)")->capture_default_str();
    sub->add_option("--search-radius", options_.refine.search_radius, "Largest displacement searched (px)")
        ->capture_default_str();
    sub->add_option("--iterations", options_.refine.max_iterations)->capture_default_str();
    sub->add_option("--converge-px", options_.refine.converge_px, "Stop when the corners move less (px)")
        ->capture_default_str();
    sub->add_option("--min-score", options_.refine.min_score, "patches: smallest NCC peak used")->capture_default_str();
  }

  void AddValidateOptions(CLI::App* sub) {
    sub->add_option("--min-psr", options_.validate.min_psr, "dense: peak-to-sidelobe ratio needed")
        ->capture_default_str();
    sub->add_option("--max-offset", options_.validate.max_offset_px,
                    "dense: reject when the alignment would move H further than this (px)")
        ->capture_default_str();
    sub->add_option("--max-log10-nfa", options_.validate.max_log10_nfa, "patches: accept when log10 NFA is below this")
        ->capture_default_str();
    sub->add_option("--max-drift", options_.validate.max_drift_px,
                    "Reject when refinement moved the corners further from the coarse H (px; 0: off)")
        ->capture_default_str();
  }

  Homography RunCoarse(const std::string& out) {
    std::vector<double> geotransform;
    if (!ref_.empty()) geotransform = ReadGeotransform(ref_);
    bool qgis = false;
    const auto points = ReadControlPoints(points_, geotransform, &qgis);
    Require(!qgis || !ref_.empty(), points_,
            ": a QGIS .points file holds map coordinates (mapX, mapY), not "
            "pixels: give --ref, the reference image, whose geotransform turns them into its pixels (for an "
            "ungeoreferenced reference, QGIS's pixel coordinates of it are used)");
    CoarseResult r = EstimateCoarse(points, coarse_options_);
    const auto outside = PointsOutside(points, src_.empty() ? cv::Size() : RasterSize(src_),
                                       ref_.empty() ? cv::Size() : RasterSize(ref_));
    r.warnings.insert(r.warnings.end(), outside.begin(), outside.end());
    for (const auto& w : r.warnings) std::cerr << "mapglue: warning: " << w << "\n";
    WriteCoarseJson(out, r, points, points_);
    std::cout << "coarse: " << r.num_inliers << "/" << r.num_points << " inliers, RMS " << cv::format("%.2f", r.rms_px)
              << " px, max " << cv::format("%.2f", r.max_px) << " px -> " << out << "\n";
    return r.H_ref_from_src;
  }

  static void Print(const AnnotateSummary& s) {
    std::cout << "tiles " << s.tiles << ": kept " << s.kept << ", rejected " << s.rejected << ", skipped "
              << s.skipped_outside << " outside and " << s.skipped_empty << " empty; " << s.processed << " processed, "
              << s.resumed << " already done\n";
  }

  CLI::App *coarse_ = nullptr, *tile_ = nullptr, *refine_ = nullptr, *validate_ = nullptr, *run_ = nullptr;
  std::string points_, src_, ref_, h_path_, out_;
  int only_scene_ = -1;
  bool quiet_ = false;
  CoarseOptions coarse_options_;
  AnnotateOptions options_;
};

}  // namespace

std::unique_ptr<Command> MakeAnnotateCommand() {
  return std::make_unique<AnnotateCommand>();
}

}  // namespace mapglue::cli
