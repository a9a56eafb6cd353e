// `mapglue match`: register two images; writes matches, the homography, and check pictures.
#include <filesystem>
#include <iostream>

#include "cli_util.h"
#include "commands.h"
#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/timer.h"
#include "mapglue/mapglue.h"
#include "mapglue/viz/draw.h"

namespace mapglue::cli {
namespace {

class MatchCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override {
    CLI::App* sub = app.add_subcommand("match", "Match two images and estimate the homography between them");
    sub->add_option("image0", path0_, "Source image")->required();
    sub->add_option("image1", path1_, "Reference image")->required();
    sub->add_option("--method", options_.method,
                    "fastmapglue, mapglue (and the ablations), sift, orb, akaze; several joined by '+' "
                    "(fastmapglue+sift, the default) keep the registration the matches support best")
        ->capture_default_str();
    sub->add_option("--model", options_.model.weights, "Model file (default: the installed weights of --method)");
    sub->add_option("--semantic", options_.model.semantic_weights,
                    "MobileSAM image encoder (safetensors), for the semantic models (mapglue, ...)");
    sub->add_option("--max-keypoints", options_.model.max_keypoints)->capture_default_str();
    sub->add_option("--max-side", options_.max_side, "Images are scaled down to this longer side for matching")
        ->capture_default_str();
    sub->add_option("--device", options_.model.device, "cpu or cuda")->capture_default_str();
    sub->add_option("--precision", options_.model.precision, "Matcher arithmetic: auto, fp32 or bf16")
        ->capture_default_str();
    sub->add_option("--ransac-threshold", options_.ransac.threshold, "Inlier threshold (px of the matched images)")
        ->capture_default_str();
    sub->add_option("--ransac-iterations", options_.ransac.max_iterations)->capture_default_str();
    sub->add_option("--ransac-confidence", options_.ransac.confidence)->capture_default_str();
    flags_.Add(sub, &options_);
    sub->add_option("--refine-max-side", options_.refine_max_side,
                    "The refinement runs on the input images scaled down to this longer side")
        ->capture_default_str();
    sub->add_option("--out", out_, "Output folder")->required();
    return sub;
  }

  int Run() override {
    Stopwatch total;
    Require(!out_.empty(), "--out: an output folder is required (\"\" would write into the current folder)");
    flags_.Apply(&options_);
    ImageMatcher matcher(options_);
    MatchResult r = matcher.Match(path0_, path1_);
    const PairResult& matched = r.registration;
    // result.json last: present, it says the set beside it is whole (core/files.h).
    OutputSet set(out_, {"matches.csv", "matches.png", "overlay.png", "result.json"});
    set.Write("matches.csv", [&](const std::string& path) { WriteTextAtomically(path, MatchesCsv(r)); });
    set.Write("matches.png", [&](const std::string& path) {
      SaveImage(path, DrawMatches(r.matched0.rgb, r.matched1.rgb, matched.points0, matched.points1,
                                  matched.homography.inliers, flags_.draw_outliers));
    });
    if (r.success)
      set.Write("overlay.png", [&](const std::string& path) {
        SaveImage(path, CheckerboardOverlay(r.matched0.rgb, r.matched1.rgb, matched.homography.H));
      });
    r.seconds.total = total.seconds();  // with the model loading and the pictures
    set.Write("result.json", [&](const std::string& path) { WriteTextAtomically(path, ToJson(r).dump(2) + "\n"); });
    set.Finish();
    const std::string& method = options_.method;
    if (!options_.model.semantic_weights.empty())
      std::cout << "match: semantic descriptors from " << options_.model.semantic_weights << "\n";
    std::cout << "match: " << method << (r.candidates.size() > 1 ? " (" + r.method + " won)" : "") << ", "
              << matched.matches.size() << " matches, " << r.num_inliers << " inliers, "
              << (r.success ? "homography found" : "no homography (" + r.failure + ")") << ", "
              << total.seconds() << " s; wrote " << out_ << "\n";
    return 0;
  }

 private:
  std::string path0_, path1_, out_;
  MatchOptions options_;
  RegistrationFlags flags_;
};

}  // namespace

std::unique_ptr<Command> MakeMatchCommand() { return std::make_unique<MatchCommand>(); }

}  // namespace mapglue::cli
