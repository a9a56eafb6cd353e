#include "mapglue/pipeline/pipeline.h"

#include <algorithm>
#include <cmath>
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

namespace mapglue {

namespace {

// Below this the extractors have nothing to work with (OpenCV's fail inside; SuperPoint needs a cell).
constexpr int kMinSide = 16;

// How many of the matches lie within `threshold` of H, and the log10 NFA of that count
// (Log10MatchNfa over `size`, image1's): what the rotation search and the ensemble rank by.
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

}  // namespace

nlohmann::json ToJson(const RotationCandidate& c) {
  return {{"angle_deg", c.angle_deg}, {"matches", c.matches},
          {"inliers", c.inliers},     {"residual_px", c.residual_px},
          {"agreeing", c.agreeing},   {"log10_nfa", c.log10_nfa},
          {"success", c.success},     {"estimate", c.success ? HomographyJson(c.H) : nlohmann::json(nullptr)}};
}

nlohmann::json ToJson(const RematchStats& m) {
  return {{"tried", m.tried},
          {"kept", m.kept},
          {"log10_nfa_before", m.log10_nfa_before},
          {"log10_nfa_after", m.log10_nfa_after},
          {"matches", m.matches},
          {"inliers", m.inliers}};
}

nlohmann::json EnsembleJson(const std::vector<EnsembleCandidate>& candidates, size_t winner) {
  if (candidates.size() < 2) return nullptr;
  nlohmann::json list = nlohmann::json::array();
  for (const auto& c : candidates)
    list.push_back({{"method", c.method},
                    {"success", c.success},
                    {"matches", c.matches},
                    {"inliers", c.inliers},
                    {"rotation_deg", c.rotation_deg},
                    {"verification_score", c.score},
                    {"agreeing", c.agreeing},
                    {"log10_nfa", c.log10_nfa},
                    {"cross_log10_nfa", c.cross_log10_nfa},
                    {"null_log10_nfa", c.null_log10_nfa},
                    {"skipped", c.skipped},
                    {"seconds", c.seconds},
                    {"estimate", c.success ? HomographyJson(c.H) : nlohmann::json(nullptr)}});
  return {{"winner", candidates[winner].method}, {"candidates", list}};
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

size_t ChooseEnsembleWinner(const std::vector<EnsembleCandidate>& candidates, const std::vector<size_t>& succeeded,
                            bool agree) {
  if (succeeded.empty()) return 0;
  const size_t first = succeeded.front();
  if (agree) return first;
  // The first is kept over others that none of its matches support and whose own evidence, net
  // of their null, is less than 1 / kEnsembleUnsupportedShare times its own.
  bool keep_first = candidates[first].log10_nfa <= kEnsembleFirstMeaningful;
  for (size_t a = 1; a < succeeded.size() && keep_first; ++a) {
    const EnsembleCandidate& other = candidates[succeeded[a]];
    keep_first = other.cross_log10_nfa > kEnsembleMinCrossSupport &&
                 candidates[first].log10_nfa <= kEnsembleUnsupportedShare * (other.log10_nfa - other.null_log10_nfa);
  }
  if (keep_first) return first;
  size_t winner = first;
  double best = std::numeric_limits<double>::infinity();
  for (const size_t i : succeeded) {
    const double evidence = candidates[i].Evidence();
    if (evidence < best) best = evidence, winner = i;
  }
  return winner;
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
  cv::Mat out;
  const int k = static_cast<int>(std::lround(turns)) % 4;
  if (quarter && (k == 0)) {
    out = image.rgb.clone();
  } else if (quarter) {
    const int code = (k == 1 || k == -3)   ? cv::ROTATE_90_COUNTERCLOCKWISE
                     : (k == 2 || k == -2) ? cv::ROTATE_180
                                           : cv::ROTATE_90_CLOCKWISE;
    cv::rotate(image.rgb, out, code);
  } else {
    cv::warpAffine(image.rgb, out, cv::Mat(cv::Matx23d(R(0, 0), R(0, 1), R(0, 2), R(1, 0), R(1, 1), R(1, 2))),
                   cv::Size(out_w, out_h), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  }
  Image rotated = ImageFromRgb(out, image.source);
  rotated.original_size = image.original_size;
  rotated.from_original = R * image.from_original;
  return rotated;
}

namespace {

bool Better(const HomographyResult& a, const HomographyResult& b) {
  if (a.success != b.success) return a.success;
  if (a.num_inliers != b.num_inliers) return a.num_inliers > b.num_inliers;
  return a.residual_px < b.residual_px;
}

// RegistrationOptions::rematch on `best` (a registration in image0's own pixels, H found).
void Rematch(Method& method, const Image& image0, const Features& features1, const RegistrationOptions& options,
             PairResult* best) {
  const cv::Size size1 = features1.image_size;
  int agreeing = 0;
  double nfa = 0;
  MatchAgreement(best->homography.H, best->points0, best->points1, options.ransac.threshold, size1, &agreeing, &nfa);
  best->rematch.log10_nfa_before = best->rematch.log10_nfa_after = nfa;
  if (options.stop_nfa < 0 && nfa <= options.stop_nfa) return;  // strong enough already
  for (int pass = 0; pass < options.rematch; ++pass) {
    const Homography H = best->homography.H;
    cv::Mat warped;
    cv::warpPerspective(image0.rgb, warped, cv::Mat(H), size1, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    Features f0;
    const double extract = TimeSeconds([&] { f0 = method.extractor().Extract(ImageFromRgb(warped, image0.source)); });
    PairResult r = MatchFeatures(method, std::move(f0), features1, options.ransac, options.refine_points);
    best->times.extract0 += extract, best->times.match += r.times.match, best->times.estimate += r.times.estimate;
    ++best->rematch.tried;
    best->rematch.matches = static_cast<int>(r.matches.size());
    best->rematch.inliers = r.homography.num_inliers;
    const RotationCandidate& c = r.rotations.front();
    if (!c.success || c.log10_nfa >= nfa) break;
    nfa = c.log10_nfa;
    // Back into image0's pixels: H_1_from_0 = H_1_from_warped * H_warped_from_0.
    const Homography back = Invert(H);
    for (auto& p : r.points0) p = cv::Point2f(Project(back, cv::Point2d(p)));
    for (auto& p : r.features0.keypoints) p = cv::Point2f(Project(back, cv::Point2d(p)));
    r.features0.image_size = image0.size();
    r.homography.H = Normalize(r.homography.H * H);
    best->features0 = std::move(r.features0);
    best->matches = std::move(r.matches);
    best->points0 = std::move(r.points0);
    best->points1 = std::move(r.points1);
    best->homography = std::move(r.homography);
    ++best->rematch.kept;
    best->rematch.log10_nfa_after = nfa;
  }
}

}  // namespace

PairResult RegisterFeatures(Method& method, const Image& image0, const Image& image1, const Features& features1,
                            const RegistrationOptions& options) {
  options.Check();
  RequireMatchable(image0, "image0");
  PairResult best;
  Homography best_rotation = Homography::eye();
  double best_angle = 0;
  StageTimes times;
  std::vector<RotationCandidate> candidates;
  for (int k = 0; k < options.rotations; ++k) {
    const double angle = 360.0 * k / options.rotations;
    Homography R = Homography::eye();
    Features f0;
    double extract = 0;
    if (k == 0) {
      extract = TimeSeconds([&] { f0 = method.extractor().Extract(image0); });
    } else {
      const Image turned = RotateImage(image0, angle, &R);
      extract = TimeSeconds([&] { f0 = method.extractor().Extract(turned); });
    }
    PairResult r = MatchFeatures(method, std::move(f0), features1, options.ransac, options.refine_points);
    times.extract0 += extract, times.match += r.times.match, times.estimate += r.times.estimate;
    RotationCandidate& c = r.rotations.front();
    c.angle_deg = angle;
    if (c.success) c.H = Normalize(r.homography.H * R);
    candidates.push_back(c);
    const bool stop = options.stop_nfa < 0 && c.success && c.log10_nfa <= options.stop_nfa;
    if (k == 0 || Better(r.homography, best.homography)) best = std::move(r), best_rotation = R, best_angle = angle;
    if (stop) break;
  }
  // Back into image0's pixels: H_1_from_0 = H_1_from_turned * R_turned_from_0.
  const Homography back = Invert(best_rotation);
  for (auto& p : best.points0) p = cv::Point2f(Project(back, cv::Point2d(p)));
  for (auto& p : best.features0.keypoints) p = cv::Point2f(Project(back, cv::Point2d(p)));
  best.features0.image_size = image0.size();
  if (best.homography.success) best.homography.H = Normalize(best.homography.H * best_rotation);
  best.rotation_deg = best_angle;
  best.rotations = std::move(candidates);
  best.times = times;
  if (options.rematch > 0 && best.homography.success) Rematch(method, image0, features1, options, &best);
  if (options.refine) RefineRegistration(&best, image0, image1, options.Refinement());
  return best;
}

void RefineRegistration(PairResult* result, const Image& image0, const Image& image1,
                        const RefineHomographyOptions& options) {
  if (!result->homography.success) return;
  result->refine_seconds = TimeSeconds(
      [&] { result->refinement = RefineHomography(image0.rgb, image1.rgb, result->homography.H, options); });
  result->refined = true;
  result->homography.H = result->refinement.H;  // the input H when refused
}

PairResult RegisterPair(Method& method, const Image& image0, const Image& image1, const RegistrationOptions& options) {
  RequireMatchable(image1, "image1");
  Features f1;
  const double t1 = TimeSeconds([&] { f1 = method.extractor().Extract(image1); });
  PairResult r = RegisterFeatures(method, image0, image1, f1, options);
  r.times.extract1 = t1;
  return r;
}

double VerificationScore(const PairResult& result, const Image& image0, const Image& image1) {
  if (!result.homography.success) return -1;
  if (result.refined && result.refinement.score_after != 0)
    return result.refinement.accepted ? result.refinement.score_after : result.refinement.score_before;
  const RefineHomographyOptions o;
  const cv::Mat f0 = StructureFeatures(image0.rgb, o.feature_sigma, o.feature_blur);
  const cv::Mat f1 = StructureFeatures(image1.rgb, o.feature_sigma, o.feature_blur);
  return StructureScore(f0, f1, result.homography.H);
}

void VerifyOptions::Check() const {
  Require(min_inliers >= 4, "min inliers must be >= 4, got ", min_inliers);
  Require(min_score > -1 && min_score < 1, "min verification score must be in (-1, 1), got ", min_score);
}

double VerifyRegistration(PairResult* result, const Image& image0, const Image& image1, const VerifyOptions& options) {
  options.Check();
  HomographyResult& h = result->homography;
  if (!h.success) return -1;
  const double score = VerificationScore(*result, image0, image1);
  if (h.num_inliers < options.min_inliers) {
    h.success = false;
    h.failure = "not verified: " + std::to_string(h.num_inliers) + " inliers (need " +
                std::to_string(options.min_inliers) + ")";
  } else if (score < options.min_score) {
    h.success = false;
    h.failure = "not verified: the images do not agree under H (structure NCC " + std::to_string(score) + ", need " +
                std::to_string(options.min_score) + ")";
  }
  return score;
}

EnsembleResult RegisterEnsemble(const std::vector<EnsembleMember>& members, const Image& image0, const Image& image1) {
  Require(!members.empty(), "an ensemble needs at least one method");
  for (size_t i = 0; i < members.size(); ++i)
    Require(members[i].method != nullptr, "ensemble member ", i, " has no method");
  EnsembleResult out;
  out.candidates.resize(members.size());
  std::vector<size_t> order(members.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::stable_partition(order.begin(), order.end(),
                        [&](size_t i) { return !IsLearnedMethod(members[i].method->name()); });
  std::vector<PairResult> results(members.size());
  bool stopped = false;
  for (const size_t i : order) {
    const EnsembleMember& m = members[i];
    EnsembleCandidate& c = out.candidates[i];
    c.method = m.method->name();
    if (stopped) {
      c.skipped = true;
      continue;
    }
    Stopwatch watch;
    PairResult& r = results[i];
    if (m.features1) {
      Features f1;
      const double t1 = TimeSeconds([&] { f1 = m.features1(); });
      r = RegisterFeatures(*m.method, image0, image1, f1, m.options);
      r.times.extract1 = t1;
    } else {
      r = RegisterPair(*m.method, image0, image1, m.options);
    }
    c.success = r.homography.success;
    c.matches = static_cast<int>(r.matches.size());
    c.inliers = r.homography.num_inliers;
    c.rotation_deg = r.rotation_deg;
    c.H = r.homography.H;
    c.score = members.size() > 1 ? VerificationScore(r, image0, image1) : (c.success ? 0.0 : -1.0);
    if (c.success) {
      MatchAgreement(r.homography.H, r.points0, r.points1, m.options.ransac.threshold, image1.rgb.size(), &c.agreeing,
                     &c.log10_nfa);
    }
    c.seconds = watch.seconds();
    stopped = c.success && m.options.stop_nfa < 0 && c.log10_nfa <= m.options.stop_nfa;
  }
  // Two registrations of image0 agree when their H are within twice the RANSAC threshold at
  // image0's corners.
  const auto same = [&](const Homography& a, const Homography& b, double threshold) {
    return MeanCornerError(a, b, image0.size()) < 2 * threshold;
  };
  // The other members' matches as independent evidence for each H: a wrong H that the learned
  // model's clustered wrong matches support finds no support among SIFT's, a right one does.
  for (size_t i = 0; i < members.size(); ++i) {
    EnsembleCandidate& c = out.candidates[i];
    if (!c.success) continue;
    const double threshold = members[i].options.ransac.threshold;
    for (size_t j = 0; j < members.size(); ++j) {
      if (j == i || out.candidates[j].skipped) continue;
      int agreeing = 0;
      double nfa = 0;
      MatchAgreement(results[i].homography.H, results[j].points0, results[j].points1, threshold, image1.rgb.size(),
                     &agreeing, &nfa);
      c.cross_log10_nfa += nfa;
    }
    // The member's own null: the strongest of its rotation candidates that found another H.
    for (const RotationCandidate& k : results[i].rotations)
      if (k.success && !same(k.H, results[i].homography.H, threshold))
        c.null_log10_nfa = std::min(c.null_log10_nfa, k.log10_nfa);
  }
  std::vector<size_t> succeeded;
  for (const size_t i : order)
    if (out.candidates[i].success) succeeded.push_back(i);
  bool agree = true;
  for (size_t a = 0; a < succeeded.size(); ++a)
    for (size_t b = a + 1; b < succeeded.size(); ++b) {
      const size_t i = succeeded[a], j = succeeded[b];
      agree = agree && same(results[i].homography.H, results[j].homography.H,
                            std::max(members[i].options.ransac.threshold, members[j].options.ransac.threshold));
    }
  out.winner = ChooseEnsembleWinner(out.candidates, succeeded, agree);
  out.best = std::move(results[out.winner]);
  return out;
}

}  // namespace mapglue
