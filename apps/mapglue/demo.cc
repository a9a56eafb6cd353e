// `mapglue demo`: generate a map/aerial pair, warp the aerial image by a Normal transform, match
// it back, and write pictures and numbers of the result.
#include <cmath>
#include <filesystem>
#include <limits>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "cli_util.h"
#include "commands.h"
#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/core/json_util.h"
#include "mapglue/mapglue.h"
#include "mapglue/pipeline/model.h"
#include "mapglue/viz/draw.h"

namespace mapglue::cli {
namespace {

class DemoCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override {
    CLI::App* sub = app.add_subcommand("demo", "Match a generated map/aerial pair and write matches.png, "
                                               "overlay.png and result.json");
    sub->add_option("--out", out_, "Output folder")->capture_default_str();
    sub->add_option("--method", method_,
                    "Matching method (default: fastmapglue+sift when fastmapglue's weights are installed, else sift)");
    sub->add_option("--seed", seed_, "Seed of the scene and of the transform")->capture_default_str();
    sub->add_option("--reference", reference_,
                    "What the warped aerial image is matched against: the map render (cross-modal) or a "
                    "second, photometrically changed aerial render (same modality)")
        ->check(CLI::IsMember({"map", "aerial"}))
        ->capture_default_str();
    sub->add_option("--width", scene_.size.width, "Scene width")->capture_default_str();
    sub->add_option("--height", scene_.size.height, "Scene height")->capture_default_str();
    flags_.Add(sub, &options_);
    return sub;
  }

  int Run() override {
    scene_.seed = seed_;
    scene_.Check();
    const SyntheticScene scene = GenerateScene(scene_);
    // The aerial image is the source: warp it by a Normal transform; the map is the reference.
    std::mt19937_64 rng(CellSeed(seed_, "demo", Difficulty::kNormal, 0));
    const SampledTransform t = SampleTransform(RangesFor(Difficulty::kNormal), scene_.size, rng);
    cv::Mat warped;
    cv::warpPerspective(scene.aerial, warped, cv::Mat(t.H), scene_.size);
    const Image image0 = ImageFromRgb(warped, "synthetic aerial (warped)");
    cv::Mat reference = scene.map;
    if (reference_ == "aerial") scene.aerial.convertTo(reference, -1, 0.7, 40);  // another exposure
    const Image image1 = ImageFromRgb(reference, "synthetic " + reference_);
    const Homography truth = Invert(t.H);  // map pixels = aerial pixels before the warp

    if (method_.empty()) method_ = DefaultModelPath("fastmapglue").empty() ? "sift" : MatchOptions().method;
    options_.method = method_;
    options_.max_side = 0;  // matched as generated
    flags_.Apply(&options_);
    ImageMatcher matcher(options_);
    const MatchResult r = matcher.Match(image0, image1);
    const PairResult& matched = r.registration;  // in the generated images' pixels, as r
    const double error = r.success ? MeanCornerError(matched.homography.H, truth, image0.size())
                                   : std::numeric_limits<double>::infinity();

    const std::filesystem::path dir(out_);
    OutputSet set(out_, {"matches.png", "overlay.png", "result.json"});  // result.json last (core/files.h)
    set.Write("matches.png", [&](const std::string& path) {
      SaveImage(path, DrawMatches(image0.rgb, image1.rgb, matched.points0, matched.points1, matched.homography.inliers,
                                  flags_.draw_outliers));
    });
    if (r.success)  // a failure gets no overlay (drawn with the true H it would look registered)
      set.Write("overlay.png", [&](const std::string& path) {
        SaveImage(path, CheckerboardOverlay(image0.rgb, image1.rgb, matched.homography.H));
      });
    // `mapglue match`'s result, and the scene's truth.
    nlohmann::json result = ToJson(r);
    result["seed"] = seed_;
    result["reference"] = reference_;
    result["image_size"] = {scene_.size.width, scene_.size.height};
    result["transform"] = {{"rotation_deg", t.rotation_deg}, {"scale", t.scale}, {"tx", t.tx}, {"ty", t.ty}};
    result["H_1_from_0_true"] = HomographyJson(truth);
    result["rotations"] = r.rotations;
    result["corner_error_px"] = NumberOrNull(error);
    set.Write("result.json", [&](const std::string& path) { WriteTextAtomically(path, result.dump(2) + "\n"); });
    set.Finish();

    std::cout << "demo: " << method_ << " matched a " << scene_.size.width << "x" << scene_.size.height
              << " aerial image, warped by a Normal transform (rotation " << std::round(t.rotation_deg)
              << " deg, scale " << t.scale << "), against the " << reference_ << "\n"
              << "  matches " << matched.matches.size() << ", inliers " << r.num_inliers << ", corner error "
              << (std::isfinite(error) ? std::to_string(error) + " px" : std::string("failed")) << ", "
              << r.seconds.total << " s\n"
              << "  wrote " << (dir / "matches.png").string() << ", "
              << (r.success ? (dir / "overlay.png").string() + ", " : std::string())
              << (dir / "result.json").string() << "\n";
    const bool classical = method_ == "sift" || method_ == "orb" || method_ == "akaze";
    if (error > 10 && reference_ == "map" && classical)
      std::cout << "  " << method_ << " did not register the map: classical descriptors do not survive the "
                << "map/photo gap (roads white in one, dark in the other). A learned model is what does; with "
                << "--reference aerial the same pipeline registers a same-modality pair.\n";
    return r.success ? 0 : 3;  // 3: no homography (the README's exit statuses)
  }

 private:
  std::string out_ = "demo-out", method_, reference_ = "map";
  uint64_t seed_ = 1;
  SceneOptions scene_;
  MatchOptions options_;
  RegistrationFlags flags_;
};

}  // namespace

std::unique_ptr<Command> MakeDemoCommand() { return std::make_unique<DemoCommand>(); }

}  // namespace mapglue::cli
