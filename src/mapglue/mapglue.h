// The library's entry point: two images in, their registration out, in the images' own pixels.
//
//   mapglue::ImageMatcher matcher;                        // fastmapglue+sift, `mapglue match`'s defaults
//   mapglue::MatchResult r = matcher.Match("a.png", "b.tif");
//   if (r.success) std::cout << r.H << "\n";                // maps a.png's pixels to b.tif's
//
// The images are scaled down to options.max_side for matching; everything in MatchResult except
// `registration` is converted back to the input images' pixels (0-based, pixel centres). The
// registration stages (rotation search, structure refinement, verification) run as `mapglue
// match` runs them, so the CLI, the Python module and a C++ caller get the same homography.
// This header does not include libtorch.
#pragma once

#include <functional>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "mapglue/core/error.h"
#include "mapglue/core/search_dirs.h"
#include "mapglue/eval/benchmark.h"
#include "mapglue/features/features.h"
#include "mapglue/geometry/estimator.h"
#include "mapglue/io/image.h"
#include "mapglue/io/image_from_mat.h"
#include "mapglue/pipeline/method.h"
#include "mapglue/pipeline/pipeline.h"

namespace mapglue {

// How two images are registered. The defaults are `mapglue match`'s.
// The estimator settings of MatchOptions (and so of `mapglue match` and `demo`).
inline RansacOptions RegistrationRansac() {
  RansacOptions r;
  r.model = "affine";
  r.threshold = 5;
  r.refit_scale = 8;
  return r;
}

struct MatchOptions {
  // A name of MethodNames(), or several joined by '+' ("fastmapglue+sift": every member registers
  // the pair and one registration is kept by the evidence of the matches, RegisterEnsemble).
  // The default: on the validation pairs it scores at or above its better member at every level
  // (NIR-VIS-RS, where SIFT is ahead at large rotations) and equals fastmapglue where SIFT finds
  // nothing (SRIF Optical-Map), for SIFT's fraction of the time.
  std::string method = "fastmapglue+sift";
  // Keypoints per image, device, precision and model files (weights "" = the installed model).
  MethodOptions model;
  // The images are scaled down (never up) to this longer side for matching; 0: matched as given.
  int max_side = 1024;
  // The robust estimate; threshold in pixels of the matched (scaled) images. Not the paper's
  // homography at 1.5 px (which `mapglue eval` keeps) but an affine model at 5 px with the robust
  // refit at 8 px: on the validation pairs (SRIF Optical-Map 121-150, NIR-VIS-RS 58-72, identical
  // matches in bench_estimator) it doubles to triples AUC@5 for the shipped model and SIFT alike.
  // Oblique views need ransac.model = "homography".
  RansacOptions ransac = RegistrationRansac();
  // Rotation search over k * 360 / rotations degrees (1, 2, 4 or 8; the quarter turns first); -1:
  // 8 for learned methods, 1 for classical ones.
  int rotations = -1;
  // Early stop (RegistrationOptions::stop_nfa): a rotation candidate, or an ensemble member, whose
  // matches agree with its H at this log10 NFA or below ends the search; 0 tries everything. On
  // the validation cells (2,048 keypoints, 640 px) wrong rotations of the learned model reached
  // -127 at best on Optical-Map and -204 on Optical-Optical, right ones -329 at the median: -300
  // keeps every answer of the full search on Optical-Map and NIR-VIS-RS (2.9 and 3.8 of 4
  // rotations tried per cell); an unturned pair stops at the first (Optical-Map pairs 121-126 as
  // given: -711 to -2949).
  double stop_nfa = -300;
  // The rotation search's orientation pass at this scale of both images, its best candidates
  // then re-matched at full resolution (RegistrationOptions::orientation_scale); 1: all at full.
  double orientation_scale = 0.5;
  // At most this many keypoints per image, the strongest, in the rotation search's orientation pass
  // (RegistrationOptions::orientation_keypoints; 0: all). The matcher's cost grows about threefold
  // per doubling of the keypoints (2,048 take 1.6 s of one core, 1,024 0.5 s).
  int orientation_keypoints = 1024;
  // Re-match passes under the estimate (RegistrationOptions::rematch): image0 warped onto image1
  // by the H found and matched again, kept only when its matches agree more strongly.
  int rematch = 1;
  // Structure refinement of the homography, accepted only when the images agree better. When the
  // images were scaled for matching it runs once more on the inputs scaled to refine_max_side.
  bool refine = true;
  int refine_max_side = 4096;
  // Sub-cell refinement of the matched points on image1's descriptor map before each estimate
  // (RegistrationOptions::refine_points; learned methods only, classical keypoints are sub-pixel
  // already).
  bool refine_points = true;
  // What a success must show beyond RANSAC finding a model.
  VerifyOptions verify;
  // The ensemble's run order (RegisterEnsemble): learned members first (false), which spares SIFT
  // where the learned member is strong (map, SAR, thermal against a photo), or classical first
  // (true), which spares the learned member where SIFT is strong (same-modality imagery; what
  // `register` uses for its many windows and tiles). Either way the choice is the same rule.
  bool classical_first = false;
  // Threads of libtorch, OpenMP and OpenCV for the whole process, set when an ImageMatcher is
  // built (InitRuntime): 0 takes $MAPGLUE_THREADS or UsableCores(), as the CLI and the Python module
  // do (results depend a little on the thread count); N > 0 sets N; -1 leaves the process's settings.
  int threads = 0;
  void Check() const;
};

// The registration settings ImageMatcher gives the ensemble member `method` (a name of
// MethodNames()): its rotations (-1: 8 for a learned method, 1 for a classical one), and the
// search, refinement and verification settings of `options`.
RegistrationOptions MatchRegistration(const MatchOptions& options, const std::string& method);

struct MatchSeconds {
  double load = 0, extract0 = 0, extract1 = 0, match = 0, estimate = 0, refine = 0, total = 0;
};

struct MatchResult {
  bool success = false;
  std::string failure;                  // why not, when !success
  Homography H = Homography::eye();     // H_1_from_0: image0 pixels to image1 pixels (result.json: null on failure)
  std::vector<cv::Point2d> points0, points1;  // [M] matched keypoints, input image pixels
  std::vector<float> scores;                  // [M] match confidence, higher is better
  std::vector<uint8_t> inliers;               // [M] 1 for an inlier of H (all 0 without H)
  int num_inliers = 0;
  double residual_px = 0;          // RMS inlier residual, pixels of the matched images
  double verification_score = -1;  // VerificationScore (-1 without H)
  std::string method;              // the method that produced it (an ensemble's winner)
  std::string source0, source1;    // the inputs' file names ("" or a label for in-memory images)
  MatchSeconds seconds;

  // As matched: the scaled images and the registration in their pixels (for drawings).
  Image matched0, matched1;
  PairResult registration;
  std::vector<EnsembleCandidate> candidates;  // one per ensemble member (empty for one method)
  size_t winner = 0;
  // What produced it: the options, the winner's resolved rotation count and stage names.
  MatchOptions options;
  int rotations = 1;
  std::string extractor, matcher;
  std::string model;  // the model file the winner ran ("" for a classical method)
  int threads = 1;    // libtorch's threads (results can depend on them)
};

// The result as `mapglue match` writes it to result.json (keys sorted; non-finite numbers null).
nlohmann::json ToJson(const MatchResult& result);

// The matches as `mapglue match` writes matches.csv: x0,y0,x1,y1,score,inlier in input pixels.
std::string MatchesCsv(const MatchResult& result);

// Builds the method(s) once (loading model files; setting options.threads), then registers pairs. One Match or Extract
// runs at a time per instance (calls from several threads are serialised).
class ImageMatcher {
 public:
  explicit ImageMatcher(MatchOptions options = {});
  ImageMatcher(const ImageMatcher&) = delete;
  ImageMatcher& operator=(const ImageMatcher&) = delete;

  const MatchOptions& options() const { return options_; }

  // Loads the two files (LoadImage: 8/16-bit, 1-4 bands, GeoTIFF) and registers them.
  MatchResult Match(const std::string& path0, const std::string& path1);
  // Registers two images held in memory at their input resolution (ImageFromMat, ImageFromRgb).
  MatchResult Match(const Image& image0, const Image& image1);
  // The same with image1's features already extracted (MemberFeatures(image1)), so that one
  // image1 matched against many image0 is extracted once. Throws Error when they do not fit.
  MatchResult Match(const Image& image0, const Image& image1, const std::vector<Features>& features1);
  // The same with member i's features of image1 given by features1(i) (MemberFeatures(image1, i)),
  // asked for only when member i runs: the members after one that reaches the early stop
  // (stop_nfa) never ask, so a caller that extracts or caches them lazily does no work for them.
  // features1 may call this matcher's MemberFeatures.
  using MemberFeatureSource = std::function<Features(size_t member)>;
  MatchResult Match(const Image& image0, const Image& image1, const MemberFeatureSource& features1);

  // The members of options.method ("fastmapglue+sift": 2), in order.
  size_t num_members() const { return methods_.size(); }
  // Every member's features of `image` as Match extracts them for image1: on the image scaled to
  // options.max_side, keypoints in that scaled image's pixels; one per member, in order.
  std::vector<Features> MemberFeatures(const Image& image);
  // Member `member`'s alone.
  Features MemberFeatures(const Image& image, size_t member);
  // What decides MemberFeatures(image, member) besides the image: the member's name and model file,
  // keypoints, device, resolved precision, threads and max_side (a cache key's part; the model file
  // by path only).
  std::string FeatureSignature(size_t member) const;
  const std::vector<std::string>& model_files() const { return model_files_; }

  // The (first) method's features of one image, keypoints in its input pixels; the image is
  // scaled to options.max_side first, and image_size is the input's size.
  Features Extract(const Image& image);

 private:
  template <typename Load>
  MatchResult Run(Load load, const std::pair<cv::Size, cv::Size>* given = nullptr,
                  const MemberFeatureSource* features1 = nullptr);

  MatchOptions options_;
  std::vector<std::unique_ptr<Method>> methods_;
  std::vector<std::string> model_files_;
  std::vector<EnsembleMember> members_;
  std::recursive_mutex mutex_;  // recursive: a MemberFeatureSource may extract with this matcher
};

// The benchmark (eval/benchmark.h) of one method, or an ensemble "a+b", as `mapglue eval --out`
// writes it: ReportToJson with options.method_options. `dataset` is an OpenDataset spec, `pairs`
// a SelectPairs range ("" = every pair).
nlohmann::json EvaluateMethod(const std::string& dataset, const std::string& pairs, const std::string& method,
                              const MethodOptions& method_options, const EvalOptions& options);

// `mapglue eval --preset match`: `base` with every registration setting of MatchOptions' defaults
// (estimator, rotation search per member, early stop, re-match, refinements, verification), so
// the benchmark scores what a user of `mapglue match` gets; its images, repeats and difficulties
// stay base's. The method of the preset is MatchOptions().method.
EvalOptions MatchPreset(EvalOptions base);

// The options.method_options of an evaluation of `members` (MakeMethods' result).
nlohmann::json MethodOptionsJson(const std::vector<std::unique_ptr<Method>>& members, const MethodOptions& options);

// find_package(mapglue) of an installed tree defines MAPGLUE_INSTALLED_WEIGHTS_DIR for its users:
// every program including this header then finds that installation's default models.
#ifdef MAPGLUE_INSTALLED_WEIGHTS_DIR
namespace detail {
inline const bool installed_weights_registered = (AddModelSearchDir(MAPGLUE_INSTALLED_WEIGHTS_DIR), true);
}  // namespace detail
#endif

}  // namespace mapglue
