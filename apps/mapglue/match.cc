// `mapglue match`: register two images; writes matches, the homography, and check pictures.
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cli_util.h"
#include "commands.h"
#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/timer.h"
#include "mapglue/io/image.h"
#include "mapglue/pipeline/pipeline.h"
#include "mapglue/viz/draw.h"

namespace mapglue::cli {
namespace {

class MatchCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override {
    CLI::App* sub = app.add_subcommand("match", "Match two images and estimate the homography between them");
    sub->add_option("image0", path0_, "Source image")->required();
    sub->add_option("image1", path1_, "Reference image")->required();
    sub->add_option("--method", method_,
                    "fastmapglue, mapglue (and the ablations), sift, orb, akaze; several joined by '+' "
                    "(fastmapglue+sift) keep the best verified registration")
        ->capture_default_str();
    sub->add_option("--model", options_.weights, "Model file (default: the installed weights of --method)");
    sub->add_option("--semantic", options_.semantic_weights,
                    "MobileSAM image encoder (safetensors), for the semantic models (mapglue, ...)");
    sub->add_option("--max-keypoints", options_.max_keypoints)->capture_default_str();
    sub->add_option("--max-side", max_side_, "Images are scaled down to this longer side for matching")
        ->capture_default_str();
    sub->add_option("--device", options_.device, "cpu or cuda")->capture_default_str();
    sub->add_option("--precision", options_.precision, "Matcher arithmetic: auto, fp32 or bf16")->capture_default_str();
    sub->add_option("--ransac-threshold", ransac_.threshold, "Inlier threshold (px of the matched images)")
        ->capture_default_str();
    sub->add_option("--ransac-iterations", ransac_.max_iterations)->capture_default_str();
    sub->add_option("--ransac-confidence", ransac_.confidence)->capture_default_str();
    flags_.Add(sub);
    sub->add_option("--refine-max-side", refine_max_side_,
                    "The refinement runs on the input images scaled down to this longer side")
        ->capture_default_str();
    sub->add_option("--out", out_, "Output folder")->required();
    return sub;
  }

  int Run() override {
    Stopwatch total;
    Require(!out_.empty(), "--out: an output folder is required (\"\" would write into the current folder)");
    const auto methods = MakeMethods(method_, options_);
    const std::vector<EnsembleMember> members = flags_.Members(methods, ransac_);
    const RegistrationOptions& registration = members.front().options;
    LoadOptions load;
    load.max_side = max_side_;
    Image image0, image1;
    const double load_seconds = TimeSeconds([&] {
      image0 = LoadImage(path0_, load);
      image1 = LoadImage(path1_, load);
    });
    const EnsembleResult ensemble = RegisterEnsemble(members, image0, image1);
    PairResult r = ensemble.best;

    // Everything written is in the input images' pixels: undo the loading resize.
    const Homography s0 = image0.from_original, s1 = image1.from_original;
    Homography h_full = Normalize(Invert(s1) * r.homography.H * s0);
    const bool scaled = image0.size() != image0.original_size || image1.size() != image1.original_size;
    if (registration.refine && r.homography.success && scaled) {
      // Once more at the input resolution (up to --refine-max-side), from the matched one's result.
      LoadOptions fine;
      fine.max_side = refine_max_side_;
      const Image full0 = LoadImage(path0_, fine), full1 = LoadImage(path1_, fine);
      const Homography f0 = full0.from_original, f1 = full1.from_original;
      PairResult at_full = r;
      at_full.homography.H = Normalize(f1 * h_full * Invert(f0));
      RefineRegistration(&at_full, full0, full1, registration.Refinement());
      r.refinement = at_full.refinement;
      r.refine_seconds += at_full.refine_seconds;
      h_full = Normalize(Invert(f1) * at_full.homography.H * f0);
      r.homography.H = Normalize(s1 * h_full * Invert(s0));
    }
    std::ostringstream csv;
    csv << "x0,y0,x1,y1,score,inlier\n" << std::setprecision(7);
    for (size_t i = 0; i < r.points0.size(); ++i) {
      const cv::Point2d p0 = Project(Invert(s0), cv::Point2d(r.points0[i]));
      const cv::Point2d p1 = Project(Invert(s1), cv::Point2d(r.points1[i]));
      csv << p0.x << "," << p0.y << "," << p1.x << "," << p1.y << "," << r.matches.scores[i] << ","
          << (r.homography.inliers.empty() ? 0 : int(r.homography.inliers[i])) << "\n";
    }
    const double verification = VerifyRegistration(&r, image0, image1, flags_.verify);
    const std::filesystem::path dir(out_);
    BeginOutputSet(dir);
    WriteTextAtomically((dir / "matches.csv").string(), csv.str());
    SaveImage((dir / "matches.png").string(),
              DrawMatches(image0.rgb, image1.rgb, r.points0, r.points1, r.homography.inliers, flags_.draw_outliers));
    if (r.homography.success)
      SaveImage((dir / "overlay.png").string(), CheckerboardOverlay(image0.rgb, image1.rgb, r.homography.H));

    nlohmann::json result = {
        {"image0", path0_},
        {"image1", path1_},
        {"method", method_},
        {"success", r.homography.success},
        {"H_1_from_0", HomographyJson(h_full)},
        {"keypoints", {r.features0.size(), r.features1.size()}},
        {"matches", r.matches.size()},
        {"inliers", r.homography.num_inliers},
        {"residual_px", r.homography.residual_px},
        {"verification_score", verification},
        {"rotation", RotationJson(r)},
        {"refinement", RefinementJson(r)},
        {"ensemble", EnsembleJson(ensemble)},
        {"seconds",
         {{"load", load_seconds},
          {"extract0", r.times.extract0},
          {"extract1", r.times.extract1},
          {"match", r.times.match},
          {"estimate", r.times.estimate},
          {"refine", r.refine_seconds},
          {"total", total.seconds()}}},
        {"options",
         {{"method", method_},
          {"model", options_.weights},
          {"semantic_weights", options_.semantic_weights},
          {"max_keypoints", options_.max_keypoints},
          {"max_side", max_side_},
          {"device", options_.device},
          {"precision", options_.precision},
          {"extractor", methods[ensemble.winner]->extractor().Name()},
          {"matcher", methods[ensemble.winner]->matcher().Name()},
          {"matched_sizes", {{image0.width(), image0.height()}, {image1.width(), image1.height()}}},
          {"ransac",
           {{"threshold", ransac_.threshold},
            {"max_iterations", ransac_.max_iterations},
            {"confidence", ransac_.confidence},
            {"sampler", registration.ransac.sampler},
            {"refit_scale", registration.ransac.refit_scale},
            {"model", registration.ransac.model}}},
          {"rotations", registration.rotations},
          {"refine", registration.refine},
          {"refine_max_side", refine_max_side_}}}};
    if (!r.homography.success) result["failure"] = r.homography.failure;
    WriteTextAtomically((dir / "result.json").string(), result.dump(2) + "\n");
    if (!options_.semantic_weights.empty())
      std::cout << "match: semantic descriptors from " << options_.semantic_weights << "\n";
    std::cout << "match: " << method_ << (methods.size() > 1 ? " (" + methods[ensemble.winner]->name() + " won)" : "")
              << ", " << r.matches.size() << " matches, " << r.homography.num_inliers
              << " inliers, " << (r.homography.success ? "homography found" : "no homography (" + r.homography.failure + ")")
              << ", " << total.seconds() << " s; wrote " << out_ << "\n";
    return 0;
  }

 private:
  std::string path0_, path1_, method_ = "fastmapglue", out_;
  int max_side_ = 1024, refine_max_side_ = 4096;
  MethodOptions options_;
  RansacOptions ransac_ = RegistrationFlags::DefaultRansac();
  RegistrationFlags flags_;
};

}  // namespace

std::unique_ptr<Command> MakeMatchCommand() { return std::make_unique<MatchCommand>(); }

}  // namespace mapglue::cli
