// The rotation search of RegisterFeatures: every orientation of image0 matched against image1,
// the candidates ranked, the finalists re-matched, refined and verified, one chosen.
#include <algorithm>
#include <cmath>
#include <functional>
#include <numeric>
#include <optional>
#include <opencv2/imgproc.hpp>
#include <utility>

#include "mapglue/core/error.h"
#include "mapglue/core/timer.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/pipeline/pipeline.h"
#include "mapglue/pipeline/pipeline_internal.h"

namespace mapglue {

namespace {

// A result on a transformed image0 (turned, or warped onto image1) moved into image0's own
// pixels: H_1_from_0 = H_1_from_transformed * H_transformed_from_0.
void IntoImagePixels(const Homography& transformed_from_image, const cv::Size& size0, PairResult* r) {
  const Homography back = Invert(transformed_from_image);
  for (auto& p : r->points0) p = cv::Point2f(Project(back, cv::Point2d(p)));
  for (auto& p : r->features0.keypoints) p = cv::Point2f(Project(back, cv::Point2d(p)));
  r->features0.image_size = size0;
  if (r->homography.success) r->homography.H = Normalize(r->homography.H * transformed_from_image);
}

// Image1's side of a result (its points and H) moved into the pixels of image1 resized by S.
void IntoImage1Frame(const Homography& S, PairResult* r) {
  for (auto& p : r->points1) p = cv::Point2f(Project(S, cv::Point2d(p)));
  if (r->homography.success) r->homography.H = Normalize(S * r->homography.H);
}

// f with only its `count` highest-scoring keypoints (all when fewer; count <= 0: all), in their
// order; the dense and fine maps are kept.
Features KeepStrongest(Features f, int count) {
  if (count <= 0 || f.size() <= static_cast<size_t>(count)) return f;
  std::vector<int> order(f.size());
  std::iota(order.begin(), order.end(), 0);
  std::nth_element(order.begin(), order.begin() + count, order.end(),
                   [&](int a, int b) { return f.scores[a] > f.scores[b]; });
  order.resize(count);
  std::sort(order.begin(), order.end());
  Features kept = f;
  kept.keypoints.clear(), kept.scores.clear();
  kept.descriptors = cv::Mat(count, f.descriptors.cols, f.descriptors.type());
  if (!f.semantic.empty()) kept.semantic = cv::Mat(count, f.semantic.cols, f.semantic.type());
  for (int i = 0; i < count; ++i) {
    kept.keypoints.push_back(f.keypoints[order[i]]);
    kept.scores.push_back(f.scores[order[i]]);
    f.descriptors.row(order[i]).copyTo(kept.descriptors.row(i));
    if (!f.semantic.empty()) f.semantic.row(order[i]).copyTo(kept.semantic.row(i));
  }
  return kept;
}

// RegistrationOptions::rematch on `best` (a registration in image0's own pixels, H found).
void Rematch(Method& method, const Image& image0, const cv::Size& size1,
             const std::function<const Features&()>& features1, const RegistrationOptions& options, PairResult* best) {
  int agreeing = 0;
  double nfa = 0;
  MatchAgreement(best->homography.H, best->points0, best->points1, options.ransac.threshold, size1, &agreeing, &nfa);
  best->rematch.log10_nfa_before = best->rematch.log10_nfa_after = nfa;
  if (options.stop_nfa < 0 && nfa <= options.stop_nfa) return;  // strong enough already
  for (int pass = 0; pass < options.rematch; ++pass) {
    const Homography H = best->homography.H;
    cv::Mat warped;
    cv::warpPerspective(image0.rgb, warped, cv::Mat(H), size1, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    Image onto1 = ImageFromRgb(warped, image0.source);
    cv::warpPerspective(image0.Valid(), onto1.valid, cv::Mat(H), size1, cv::INTER_NEAREST, cv::BORDER_CONSTANT);
    Features f0;
    const double extract = TimeSeconds([&] { f0 = method.extractor().Extract(onto1); });
    PairResult r = MatchFeatures(method, std::move(f0), features1(), options.ransac, options.refine_points);
    best->times.extract0 += extract, best->times.match += r.times.match, best->times.estimate += r.times.estimate;
    ++best->rematch.tried;
    best->rematch.matches = static_cast<int>(r.matches.size());
    best->rematch.inliers = r.homography.num_inliers;
    const RotationCandidate& c = r.rotations.front();
    if (!c.success || c.log10_nfa >= nfa) break;
    nfa = c.log10_nfa;
    IntoImagePixels(H, image0.size(), &r);
    best->features0 = std::move(r.features0);
    best->features1 = std::move(r.features1);
    best->matches = std::move(r.matches);
    best->points0 = std::move(r.points0);
    best->points1 = std::move(r.points1);
    best->homography = std::move(r.homography);
    ++best->rematch.kept;
    best->rematch.log10_nfa_after = nfa;
  }
}

// Image0 turned by `angle` (RotateImage) and scaled by `scale`, matched against image1's features
// `f1` (of image1 resized by S1), the result in the given images' own pixels.
PairResult MatchTurned(Method& method, const Image& image0, double angle, double scale, int max_keypoints,
                       const Features& f1, const Homography& S1, const RegistrationOptions& options) {
  Homography R = Homography::eye();
  Image turned = angle != 0 ? RotateImage(image0, angle, &R) : image0;
  if (scale < 1) {
    Homography S0;
    const int side = static_cast<int>(std::lround(std::max(turned.width(), turned.height()) * scale));
    turned = ResizeToMaxSide(turned, side, &S0);
    R = S0 * R;
  }
  Features f0;
  const double extract = TimeSeconds([&] { f0 = method.extractor().Extract(turned); });
  PairResult r = MatchFeatures(method, KeepStrongest(std::move(f0), max_keypoints), f1, options.ransac,
                               options.refine_points);
  r.times.extract0 = extract;
  IntoImagePixels(R, image0.size(), &r);
  if (scale < 1) IntoImage1Frame(Invert(S1), &r);  // image1's side back to its own pixels
  r.rotation_deg = angle;
  RotationCandidate& c = r.rotations.front();
  c.angle_deg = angle;
  c.scale = scale;
  c.H = c.success ? r.homography.H : Homography::eye();
  return r;
}

}  // namespace

std::vector<double> SearchAngles(int rotations) {
  Require(rotations >= 1, "rotations must be >= 1, got ", rotations);
  std::vector<double> quarter, other;
  for (int k = 0; k < rotations; ++k) ((4 * k) % rotations == 0 ? quarter : other).push_back(360.0 * k / rotations);
  quarter.insert(quarter.end(), other.begin(), other.end());
  return quarter;
}

std::vector<size_t> RankByEvidence(const std::vector<double>& log10_nfa, const std::vector<bool>& usable,
                                   double upright_share) {
  Require(log10_nfa.size() == usable.size(), "RankByEvidence: ", log10_nfa.size(), " NFAs for ", usable.size(),
          " flags");
  std::vector<size_t> order;
  for (size_t i = 0; i < log10_nfa.size(); ++i)
    if (usable[i]) order.push_back(i);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return log10_nfa[a] < log10_nfa[b]; });
  if (!order.empty() && order.front() != 0 && usable[0] && log10_nfa[0] <= upright_share * log10_nfa[order.front()]) {
    order.erase(std::find(order.begin(), order.end(), size_t{0}));
    order.insert(order.begin(), 0);
  }
  return order;
}

PairResult RegisterFeatures(Method& method, const Image& image0, const Image& image1,
                            const std::function<Features()>& features1, const RegistrationOptions& options) {
  options.Check();
  RequireMatchable(image0, "image0");
  RequireMatchable(image1, "image1");
  // Image1's features at full resolution, extracted the first time something needs them: every
  // candidate without the orientation pass, only a re-match with it.
  StageTimes extra;  // work outside the candidates' own times: image1's extractions
  std::optional<Features> full1;
  const std::function<const Features&()> get1 = [&]() -> const Features& {
    if (!full1) extra.extract1 += TimeSeconds([&] { full1 = features1(); });
    return *full1;
  };
  // The orientation pass: every rotation (the image as given first, and a strong candidate ends
  // it), at orientation_scale when the finalists are re-matched at full resolution anyway. The
  // image as given ends it at stop_nfa scaled alike (fewer matches at the pass's size give
  // proportionally weaker evidence, and the ranking would put it first anyway); the others at
  // stop_nfa itself.
  const bool cheap = options.rotations > 1 && options.orientation_scale < 1 && options.rematch > 0;
  const double scale = cheap ? options.orientation_scale : 1.0;
  const double upright_stop_nfa = options.stop_nfa * scale;
  Homography S0 = Homography::eye(), S1 = Homography::eye();
  Features small_features1;
  Image small0, small1;
  if (cheap) {
    const auto side = [scale](const Image& image) {
      return static_cast<int>(std::lround(std::max(image.width(), image.height()) * scale));
    };
    small0 = ResizeToMaxSide(image0, side(image0), &S0);
    small1 = ResizeToMaxSide(image1, side(image1), &S1);
    extra.extract1 += TimeSeconds([&] {
      small_features1 = KeepStrongest(method.extractor().Extract(small1), options.orientation_keypoints);
    });
  }
  std::vector<RotationCandidate> candidates;
  std::vector<PairResult> results;
  const std::vector<double> angles = SearchAngles(options.rotations);
  for (size_t k = 0; k < angles.size(); ++k) {
    PairResult r = MatchTurned(method, image0, angles[k], scale,
                               cheap ? options.orientation_keypoints : 0, cheap ? small_features1 : get1(), S1, options);
    candidates.push_back(r.rotations.front());
    results.push_back(std::move(r));
    const RotationCandidate& c = candidates.back();
    if (options.stop_nfa < 0 && c.success && c.log10_nfa <= (k == 0 ? upright_stop_nfa : options.stop_nfa)) break;
  }

  std::vector<double> nfa;
  std::vector<bool> success;
  for (const auto& c : candidates) nfa.push_back(c.log10_nfa), success.push_back(c.success);
  const std::vector<size_t> ranking = RankByEvidence(nfa, success, options.upright_share);
  // The finalists, the first of the ranking: re-matched, refined, verified. One whose H is the
  // same as an earlier finalist's (a neighbouring rotation of the same answer) is passed over; one
  // that verifies at the early stop's bar ends the list (nothing after it could be stronger by
  // enough to matter), and so does one that verifies far ahead of the next (finalist_share).
  const double same_px = 2 * options.ransac.threshold / scale;  // in image0's pixels
  std::vector<size_t> finalists;
  std::vector<double> final_nfa(candidates.size(), 0.0);
  std::vector<bool> verified(candidates.size(), false);
  for (size_t i = 0; i < ranking.size() && static_cast<int>(i) < options.finalists; ++i) {
    const size_t k = ranking[i];
    PairResult& r = results[k];
    RotationCandidate& c = candidates[k];
    if (std::any_of(finalists.begin(), finalists.end(), [&](size_t f) {
          return MeanCornerError(candidates[f].H, c.H, image0.size()) < same_px;
        }))
      continue;
    // Weaker in the pass than a finalist that verified, beyond the share: so are the rest.
    if (std::any_of(finalists.begin(), finalists.end(),
                    [&](size_t f) { return verified[f] && nfa[k] > options.finalist_share * nfa[f]; }))
      break;
    if (options.rematch > 0) Rematch(method, image0, image1.size(), get1, options, &r);
    if (options.refine && cheap) {
      // First at the orientation pass's scale, where the refinement's reach (max_update_px) is
      // that many more of the full images' pixels: a candidate found there and not improved by its
      // re-match can be that far off.
      const Homography h = r.homography.H;
      r.homography.H = Rescale(h, S0, S1);
      RefineRegistration(&r, small0, small1, options.Refinement());
      r.homography.H = Rescale(r.homography.H, Invert(S0), Invert(S1));
    }
    if (options.refine) RefineRegistration(&r, image0, image1, options.Refinement());
    int agreeing = 0;
    MatchAgreement(r.homography.H, r.points0, r.points1, options.ransac.threshold, image1.size(), &agreeing,
                   &final_nfa[k]);
    c.finalist = true, c.final_log10_nfa = final_nfa[k];
    for (size_t j = 0; j < candidates.size(); ++j)
      if (j != k && candidates[j].success && MeanCornerError(candidates[j].H, r.homography.H, image0.size()) >= same_px)
        c.null_log10_nfa = std::min(c.null_log10_nfa, nfa[j]);
    if (options.verify) {
      const double score = VerificationScore(r, image0, image1);
      verified[k] = VerificationFailure(r.homography, score, options.verify_options).empty() &&
                    AmbiguityFailure(score, c, options.verify_options).empty();
    } else {
      verified[k] = true;
    }
    c.verified = verified[k];
    finalists.push_back(k);
    if (verified[k] && options.stop_nfa < 0 && final_nfa[k] <= options.stop_nfa) break;
  }
  // The chosen one: the strongest verified finalist after its re-match, upright within the share.
  // (`verified` is false for the candidates that were not finalists.)
  const std::vector<size_t> final_ranking = RankByEvidence(final_nfa, verified, options.upright_share);
  const size_t chosen = !final_ranking.empty() ? final_ranking.front() : !finalists.empty() ? finalists.front() : 0;

  // Every candidate's and finalist's work counts in the times.
  StageTimes times = extra;
  double refine_seconds = 0;
  for (const PairResult& r : results) {
    times.extract0 += r.times.extract0, times.match += r.times.match, times.estimate += r.times.estimate;
    refine_seconds += r.refine_seconds;
  }
  PairResult best = std::move(results[chosen]);
  if (cheap && best.features1.image_size != image1.size()) {
    // Not re-matched: its image1 features are the pass's, moved into image1's own pixels.
    const Homography back = Invert(S1);
    for (auto& p : best.features1.keypoints) p = cv::Point2f(Project(back, cv::Point2d(p)));
    best.features1.image_size = image1.size();
  }
  best.rotations = std::move(candidates);
  best.times = times;
  best.refine_seconds = refine_seconds;
  return best;
}

PairResult RegisterFeatures(Method& method, const Image& image0, const Image& image1, const Features& features1,
                            const RegistrationOptions& options) {
  return RegisterFeatures(method, image0, image1, std::function<Features()>([&features1] { return features1; }),
                          options);
}

void RefineRegistration(PairResult* result, const Image& image0, const Image& image1,
                        const RefineHomographyOptions& options) {
  if (!result->homography.success) return;
  result->refine_seconds += TimeSeconds(
      [&] { result->refinement = RefineHomography(image0.rgb, image1.rgb, result->homography.H, options); });
  result->refined = true;
  result->homography.H = result->refinement.H;  // the input H when refused
}

PairResult RegisterPair(Method& method, const Image& image0, const Image& image1, const RegistrationOptions& options) {
  return RegisterFeatures(method, image0, image1,
                          std::function<Features()>([&] { return method.extractor().Extract(image1); }), options);
}

}  // namespace mapglue
