#include "mapglue/pipeline/pipeline.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <nlohmann/json.hpp>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <utility>

#include "mapglue/align/structure.h"
#include "mapglue/core/error.h"
#include "mapglue/core/json_util.h"
#include "mapglue/core/timer.h"
#include "mapglue/features/fine_refine.h"
#include "mapglue/features/refine_points.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/pipeline/pipeline_internal.h"

namespace mapglue {

namespace {

// Below this the extractors have nothing to work with (OpenCV's fail inside; SuperPoint needs a cell).
constexpr int kMinSide = 16;

}  // namespace

void MatchAgreement(const Homography& H, const std::vector<cv::Point2f>& points0,
                    const std::vector<cv::Point2f>& points1, double threshold, const cv::Size& size, int* agreeing,
                    double* log10_nfa) {
  *agreeing = CountBelow(ReprojectionErrors(H, points0, points1), threshold);
  *log10_nfa = Log10MatchNfa(static_cast<int>(points0.size()), *agreeing, threshold, size);
}

void RequireMatchable(const Image& image, const char* which) {
  if (image.width() >= kMinSide && image.height() >= kMinSide) return;
  const std::string name = image.source.empty() ? std::string(which) : image.source;
  // Scaled down to this size (max_side): the message gives the file's size and the remedy.
  if (image.from_original(0, 0) < 1 || image.from_original(1, 1) < 1)
    Fail(name, ": ", image.original_size.width, " x ", image.original_size.height, " px, scaled down to ",
         image.width(), " x ", image.height(), " px by max_side, is too small to match (at least ", kMinSide, " x ",
         kMinSide, "): raise max_side or set it to 0");
  Fail(name, ": ", image.width(), " x ", image.height(), " px is too small to match (at least ", kMinSide, " x ",
       kMinSide, ")");
}

nlohmann::json ToJson(const RotationCandidate& c) {
  return {{"angle_deg", c.angle_deg}, {"matches", c.matches},
          {"inliers", c.inliers},     {"residual_px", c.residual_px},
          {"agreeing", c.agreeing},   {"log10_nfa", c.log10_nfa},
          {"success", c.success},     {"finalist", c.finalist},
          {"verified", c.verified},   {"final_log10_nfa", c.final_log10_nfa},
          {"null_log10_nfa", c.null_log10_nfa}, {"scale", c.scale},
          {"estimate", c.success ? HomographyJson(c.H) : nlohmann::json(nullptr)}};
}

nlohmann::json ToJson(const RematchStats& m) {
  return {{"tried", m.tried},
          {"kept", m.kept},
          {"log10_nfa_before", m.log10_nfa_before},
          {"log10_nfa_after", m.log10_nfa_after},
          {"matches", m.matches},
          {"inliers", m.inliers}};
}

PairResult MatchPair(Method& method, const Image& image0, const Image& image1, const RansacOptions& ransac) {
  RequireMatchable(image0, "image0");
  RequireMatchable(image1, "image1");
  Features f0, f1;
  const double t0 = TimeSeconds([&] { f0 = method.extractor().Extract(image0); });
  const double t1 = TimeSeconds([&] { f1 = method.extractor().Extract(image1); });
  PairResult r = MatchFeatures(method, std::move(f0), std::move(f1), ransac);
  r.times.extract0 = t0;
  r.times.extract1 = t1;
  return r;
}

PairResult MatchFeatures(Method& method, Features features0, Features features1, const RansacOptions& ransac,
                         bool refine_points) {
  PairResult r;
  r.features0 = std::move(features0);
  r.features1 = std::move(features1);
  r.times.match = TimeSeconds([&] { r.matches = method.matcher().Match(r.features0, r.features1); });
  for (size_t i = 0; i < r.matches.size(); ++i) {
    const int a = r.matches.indices0[i], b = r.matches.indices1[i];
    Require(a >= 0 && a < static_cast<int>(r.features0.size()) && b >= 0 && b < static_cast<int>(r.features1.size()),
            method.name(), ": matcher returned an index out of range");
    r.points0.push_back(r.features0.keypoints[a]);
    r.points1.push_back(r.features1.keypoints[b]);
  }
  // Coarse to fine: the descriptor peak moves image1's points by up to a cell, then a model's fine
  // matching head (when it has one) corrects both images' points to the pixel from there.
  if (refine_points) {
    r.points_refined = true;
    r.point_refinement = RefineMatchPoints(r.features0, r.features1, r.matches, &r.points1);
  }
  RefineMatchesFineBothWays(r.features0, r.features1, &r.points0, &r.points1);
  r.times.estimate =
      TimeSeconds([&] { r.homography = EstimateHomography(r.points0, r.points1, ransac, r.matches.scores); });
  RotationCandidate c;
  c.matches = static_cast<int>(r.matches.size());
  c.inliers = r.homography.num_inliers;
  c.residual_px = r.homography.residual_px;
  c.success = r.homography.success;
  if (c.success && r.features1.image_size.area() > 0) {
    c.H = r.homography.H;
    MatchAgreement(c.H, r.points0, r.points1, ransac.threshold, r.features1.image_size, &c.agreeing, &c.log10_nfa);
  }
  r.rotations.push_back(c);
  return r;
}

void RegistrationOptions::Check() const {
  Require(rotations == 1 || rotations == 2 || rotations == 4 || rotations == 8, "rotations must be 1, 2, 4 or 8, got ",
          rotations);
  Require(finalists >= 1 && finalists <= 8, "finalists must be in 1-8, got ", finalists);
  Require(upright_share > 0 && upright_share <= 1, "the upright share must be in (0, 1], got ", upright_share);
  Require(finalist_share >= 0 && finalist_share <= 1, "the finalist share must be in [0, 1], got ", finalist_share);
  Require(orientation_keypoints >= 0, "the orientation pass's keypoints must be >= 0 (0: all), got ",
          orientation_keypoints);
  Require(orientation_scale >= 0.125 && orientation_scale <= 1, "the orientation scale must be in [0.125, 1], got ",
          orientation_scale);
  verify_options.Check();
  Require(stop_nfa <= 0, "the early stop's log10 NFA must be <= 0 (0: never stop early), got ", stop_nfa);
  Require(rematch >= 0 && rematch <= 8, "re-match passes must be in 0-8, got ", rematch);
  ransac.Check();
  refine_options.Check();
}

RefineHomographyOptions RegistrationOptions::Refinement() const {
  RefineHomographyOptions o = refine_options;
  o.affine = o.affine || ransac.model == "affine";
  return o;
}

Image RotateImage(const Image& image, double angle_deg, Homography* rotated_from_image) {
  const double turns = angle_deg / 90.0;
  const bool quarter = std::abs(turns - std::round(turns)) < 1e-9;
  const double w = image.width(), h = image.height();
  double c = std::cos(angle_deg * CV_PI / 180.0), s = std::sin(angle_deg * CV_PI / 180.0);
  if (quarter) c = std::round(c), s = std::round(s);
  // x' = c x + s y + tx, y' = -s x + c y + ty (counter-clockwise as displayed, y down), with the
  // centre of the input going to the centre of a canvas that holds the whole turned image.
  const int out_w = quarter ? static_cast<int>(std::abs(c) * w + std::abs(s) * h)
                            : static_cast<int>(std::ceil(std::abs(c) * w + std::abs(s) * h - 1e-9));
  const int out_h = quarter ? static_cast<int>(std::abs(s) * w + std::abs(c) * h)
                            : static_cast<int>(std::ceil(std::abs(s) * w + std::abs(c) * h - 1e-9));
  const double cx = (w - 1) / 2, cy = (h - 1) / 2, ox = (out_w - 1) / 2.0, oy = (out_h - 1) / 2.0;
  const Homography R(c, s, ox - c * cx - s * cy, -s, c, oy + s * cx - c * cy, 0, 0, 1);
  if (rotated_from_image) *rotated_from_image = R;
  const int k = static_cast<int>(std::lround(turns)) % 4;
  // Multiples of 90 degrees are exact pixel permutations; other angles are resampled.
  const auto turn = [&](const cv::Mat& m, int interpolation) {
    cv::Mat out;
    if (quarter && k == 0) {
      out = m.clone();
    } else if (quarter) {
      cv::rotate(m, out,
                 (k == 1 || k == -3)   ? cv::ROTATE_90_COUNTERCLOCKWISE
                 : (k == 2 || k == -2) ? cv::ROTATE_180
                                       : cv::ROTATE_90_CLOCKWISE);
    } else {
      cv::warpAffine(m, out, cv::Mat(cv::Matx23d(R(0, 0), R(0, 1), R(0, 2), R(1, 0), R(1, 1), R(1, 2))),
                     cv::Size(out_w, out_h), interpolation, cv::BORDER_CONSTANT);
    }
    return out;
  };
  const cv::Mat out = turn(image.rgb, cv::INTER_LINEAR);
  // The canvas beyond a turned image is nodata, so that no keypoint sits on its edge.
  const cv::Mat valid = quarter ? (image.valid.empty() ? cv::Mat() : turn(image.valid, cv::INTER_NEAREST))
                                : turn(image.Valid(), cv::INTER_NEAREST);
  Image rotated = ImageFromRgb(out, image.source);
  rotated.valid = valid;
  rotated.original_size = image.original_size;
  rotated.from_original = R * image.from_original;
  return rotated;
}

double VerificationScore(const PairResult& result, const Image& image0, const Image& image1) {
  if (!result.homography.success) return -1;
  // The refinement's score is the same one over all pixels; with nodata it is computed anew.
  if (result.refined && result.refinement.score_after != 0 && image0.valid.empty() && image1.valid.empty())
    return result.refinement.accepted ? result.refinement.score_after : result.refinement.score_before;
  const RefineHomographyOptions o;
  const cv::Mat f0 = StructureFeatures(image0.rgb, o.feature_sigma, o.feature_blur);
  const cv::Mat f1 = StructureFeatures(image1.rgb, o.feature_sigma, o.feature_blur);
  // Nodata and the band along its edge (where the features see the fill) are not compared.
  const int guard = StructureGuard(o.feature_sigma, o.feature_blur);
  const auto data = [guard](const Image& image) {
    cv::Mat valid;
    if (!image.valid.empty())
      cv::erode(image.valid, valid, cv::getStructuringElement(cv::MORPH_RECT, {2 * guard + 1, 2 * guard + 1}));
    return valid;
  };
  return StructureScore(f0, f1, result.homography.H, 1, nullptr, data(image0), data(image1));
}

void VerifyOptions::Check() const {
  Require(min_inliers >= 4, "min inliers must be >= 4, got ", min_inliers);
  Require(min_score > -1 && min_score < 1, "min verification score must be in (-1, 1), got ", min_score);
  Require(distinct_share >= 0, "distinct share must be >= 0, got ", distinct_share);
}

std::string VerificationFailure(const HomographyResult& h, double score, const VerifyOptions& options) {
  if (!h.success) return h.failure.empty() ? "no homography" : h.failure;
  if (h.num_inliers < options.min_inliers)
    return "not verified: " + std::to_string(h.num_inliers) + " inliers (need " + std::to_string(options.min_inliers) +
           ")";
  if (score < options.min_score)
    return "not verified: the images do not agree under H (structure NCC " + std::to_string(score) + ", need " +
           std::to_string(options.min_score) + ")";
  return "";
}

std::string AmbiguityFailure(double score, const RotationCandidate& chosen, const VerifyOptions& options) {
  if (score >= options.sure_score || chosen.null_log10_nfa >= 0 ||
      chosen.final_log10_nfa <= options.distinct_share * chosen.null_log10_nfa)
    return "";
  char text[256];
  std::snprintf(text, sizeof text,
                "not verified: another orientation's matches back a different H about as strongly (log10 NFA %.1f "
                "against %.1f; under a structure NCC of %.2f, at %.3f, it needs %.1fx)",
                chosen.final_log10_nfa, chosen.null_log10_nfa, options.sure_score, score, options.distinct_share);
  return text;
}

const RotationCandidate* KeptFinalist(const PairResult& result) {
  for (const RotationCandidate& c : result.rotations)
    if (c.finalist && c.angle_deg == result.rotation_deg) return &c;
  return nullptr;
}

std::string VerificationFailure(const PairResult& result, double score, const VerifyOptions& options) {
  const std::string failure = VerificationFailure(result.homography, score, options);
  const RotationCandidate* chosen = KeptFinalist(result);
  return !failure.empty() || chosen == nullptr ? failure : AmbiguityFailure(score, *chosen, options);
}

double VerifyRegistration(PairResult* result, const Image& image0, const Image& image1, const VerifyOptions& options) {
  options.Check();
  HomographyResult& h = result->homography;
  if (!h.success) return -1;
  const double score = VerificationScore(*result, image0, image1);
  const std::string failure = VerificationFailure(*result, score, options);
  if (!failure.empty()) h.success = false, h.failure = failure;
  return score;
}

}  // namespace mapglue
