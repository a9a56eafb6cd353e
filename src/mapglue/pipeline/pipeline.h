// One pair through a method: extract both images, match, estimate the homography; and the
// registration stages after the matcher (rotation search).
#pragma once

#include <functional>
#include <nlohmann/json_fwd.hpp>
#include <vector>

#include "mapglue/align/refine_homography.h"
#include "mapglue/features/refine_points.h"
#include "mapglue/geometry/estimator.h"
#include "mapglue/io/image.h"
#include "mapglue/pipeline/method.h"

namespace mapglue {

struct StageTimes {
  double extract0 = 0, extract1 = 0, match = 0, estimate = 0;  // seconds (sums over rotation candidates)
  double total() const { return extract0 + extract1 + match + estimate; }
};

// One hypothesis of the rotation search: image0 turned by angle_deg before matching.
struct RotationCandidate {
  double angle_deg = 0;
  int matches = 0, inliers = 0;
  double residual_px = 0;  // RMS over the inliers (0 when no homography was found)
  bool success = false;
  int agreeing = 0;                  // matches within the RANSAC threshold of H
  double log10_nfa = 0;              // Log10MatchNfa of `agreeing` of `matches` (0 without H)
  Homography H = Homography::eye();  // this candidate's estimate in image0's own pixels (unrefined)
  // Finalists (RegistrationOptions::finalists) are re-matched, refined and verified before one
  // is chosen: whether this one was, whether it passed the verification (true when it is off),
  // and its log10 NFA after the re-match (its `log10_nfa` when nothing was re-matched).
  bool finalist = false, verified = false;
  double final_log10_nfa = 0;
  // A finalist's null: the strongest log10 NFA in the orientation pass of a candidate whose H is
  // another (0 when none): how strongly the matcher's matches back a different answer here.
  double null_log10_nfa = 0;
  double scale = 1;  // the resolution it was matched at, relative to the images given
};

// The re-match under the estimate (RegistrationOptions::rematch): passes tried and kept, and the
// log10 match NFA before the first pass and after the last kept one.
struct RematchStats {
  int tried = 0, kept = 0;
  double log10_nfa_before = 0, log10_nfa_after = 0;
  int matches = 0, inliers = 0;  // of the last pass tried
};

// As result.json and eval's saved cells write them: every field, H as "estimate" (null without H).
nlohmann::json ToJson(const RotationCandidate& candidate);
nlohmann::json ToJson(const RematchStats& rematch);

struct PairResult {
  Features features0, features1;  // features0 of the winning rotation, keypoints in image0's pixels
  Matches matches;
  std::vector<cv::Point2f> points0, points1;  // [M] matched keypoints as refined, pixels of the given images
  HomographyResult homography;                // H maps image0 pixels to image1 pixels
  StageTimes times;
  double rotation_deg = 0;                   // the winning rotation of image0 (0 without a search)
  std::vector<RotationCandidate> rotations;  // every candidate tried, in order (one without a search)
  RematchStats rematch;                      // the re-match passes under the estimate
  bool points_refined = false;               // RefineMatchPoints ran on these matches
  PointRefinementStats point_refinement;     // its outcome (refined points, their mean move)
  bool refined = false;                      // structure refinement ran (RefineRegistration)
  RefineHomographyResult refinement;         // its outcome; homography.H is its H when accepted
  double refine_seconds = 0;
};

PairResult MatchPair(Method& method, const Image& image0, const Image& image1, const RansacOptions& ransac = {});

// The same from features already extracted (times.extract* are left at zero). refine_points:
// image1's matched points are moved to their descriptor peak first (RegistrationOptions).
PairResult MatchFeatures(Method& method, Features features0, Features features1, const RansacOptions& ransac = {},
                         bool refine_points = false);

// What a reported success must show, beyond RANSAC finding a model: enough inliers, and images
// that agree under H (VerificationScore; two empty images, or unrelated ones, score about 0).
// A registration of the rotation search whose score is marginal, under `sure_score`, must also
// be singled out by its matches: its log10 NFA after the re-match (RotationCandidate::
// final_log10_nfa) at least `distinct_share` times its null (null_log10_nfa), the strongest
// orientation of the pass that found another H. Without it, 8 registrations on the validation
// cells verify under 0.1, all wrong (10-512 px off) with 0.2-1.9x their null; it refuses them
// (one hands over to its right second finalist). The one right registration under 0.1 among the
// asset pairs (sar-visible L2/R2, 0.099) has 6.8x; map-visible L2/R2, a map turned 180 deg that
// the model does not register, reaches 0.070 with 0.57x: a false success without it
// (docs/benchmark.md).
struct VerifyOptions {
  int min_inliers = 10;
  double min_score = 0.05;
  double sure_score = 0.1;
  double distinct_share = 2.0;
  void Check() const;
};

struct RegistrationOptions {
  // Rotation search: image0 is turned by k * 360 / rotations degrees (k = 0 .. rotations - 1,
  // counter-clockwise as displayed, in SearchAngles' order: the quarter turns first) about its
  // centre and each copy matched against image1's features. 1, 2, 4 or 8. The candidates are
  // ranked by the log10 NFA of their matches under their H (lowest first), except that the image
  // as given (k = 0; most GIS pairs come north-up) goes first while its log10 NFA is at least
  // `upright_share` of the best one's. The first `finalists` of that ranking are each
  // re-matched, refined and verified (as the options below say), and the chosen one is the
  // strongest after its re-match among those that verify (the upright one within the same
  // share); a finalist that fails verification hands over to the next. When none verifies the
  // first is returned (and fails the caller's verification).
  // A finalist whose H is an earlier one's (within twice the RANSAC threshold at image0's corners,
  // at the pass's resolution) is not re-matched again; one that verifies at stop_nfa ends the list,
  // and so does one that verifies with evidence far ahead of the next (finalist_share).
  // Re-matching two matters: on the Optical-Infrared validation cells a wrong orientation ranked
  // first verifies, and only the second's re-match shows the right one stronger.
  int rotations = 1;
  int finalists = 2;
  double upright_share = 0.8;
  // Once a finalist verifies, a later one is re-matched only if its orientation-pass log10 NFA
  // reaches this share of the verified one's (0: every finalist is tried). On the validation
  // cells 0.6 left every AUC unchanged and cut the Optical-Infrared group's time by 24 %.
  double finalist_share = 0.6;
  // With rotations > 1 and a re-match, the orientation pass matches both images scaled by this
  // (a quarter of the pixels at 0.5) and only the finalists at full resolution, through their
  // re-match. There the image as given ends the search at stop_nfa * orientation_scale. 1: every
  // rotation at full resolution.
  double orientation_scale = 0.5;
  // The orientation pass's candidates use at most this many keypoints of each image, the
  // strongest (0: all the extractor gives); the re-match uses all of them (at 1,024 it lost 2-3
  // AUC@5 on the Normal and Hard Optical-Map validation cells).
  int orientation_keypoints = 1024;
  // Early stop: a hypothesis whose matches agree with its H at least this strongly (log10 NFA at
  // or below it) ends the search: the rotation search at that candidate (in SearchAngles'
  // order), and an ensemble (RegisterEnsemble) at that member. 0 never stops early.
  double stop_nfa = 0;
  RansacOptions ransac;
  // Re-match under the estimate, this many passes: image0 warped by the current H onto image1's
  // frame, extracted and matched against image1's features again, so that the matcher sees a
  // pair that is already aligned (its Easy case) whatever the rotation, scale and perspective
  // were; H becomes the pass's H composed with the warp. A pass is kept only when its matches
  // agree with their H more strongly than the current ones (lower log10 match NFA); the first
  // refused pass ends them. An estimate already at the early stop's bar (stop_nfa) is not
  // re-matched: on the Optical-Map validation cells no estimate that strong was changed by it.
  // 0: off.
  int rematch = 0;
  // Structure refinement of the winner's H (RefineRegistration on the images given), accepted
  // only when the structure agreement of the two images rises (align/refine_homography.h).
  bool refine = false;
  RefineHomographyOptions refine_options;
  // Before each estimate, image1's matched points are moved to the peak of their descriptor
  // similarity over image1's cells (RefineMatchPoints, features/refine_points.h): sub-cell
  // positions for keypoints on the 8 px lattice. Methods without a dense map are unchanged.
  bool refine_points = false;
  // Whether a finalist must pass VerifyRegistration(verify_options) to be chosen (and an
  // ensemble member's registration to be kept, RegisterEnsemble).
  bool verify = false;
  VerifyOptions verify_options;
  void Check() const;
  // refine_options, affine when the estimator fits affine maps (so refinement keeps the model).
  RefineHomographyOptions Refinement() const;
};

// Sets the search, estimation and refinement settings that RegistrationOptions, EvalOptions and
// MatchOptions name alike (early stop, orientation pass, re-match, RANSAC, refinements) from
// `from` on `to`; the rotations and the verification are each caller's.
template <typename From, typename To>
void CopySearchSettings(const From& from, To* to) {
  to->stop_nfa = from.stop_nfa;
  to->orientation_scale = from.orientation_scale;
  to->orientation_keypoints = from.orientation_keypoints;
  to->rematch = from.rematch;
  to->ransac = from.ransac;
  to->refine = from.refine;
  to->refine_points = from.refine_points;
}

// How many of the matches lie within `threshold` of H, and the log10 NFA of that count
// (Log10MatchNfa over `size`, image1's): what the rotation search and the ensemble rank by.
void MatchAgreement(const Homography& H, const std::vector<cv::Point2f>& points0,
                    const std::vector<cv::Point2f>& points1, double threshold, const cv::Size& size, int* agreeing,
                    double* log10_nfa);

// The angles the rotation search tries, in its order (the early stop ends it at the first strong
// one): k * 360 / rotations, the quarter turns first (0, 90, 180, 270, then 45, 135, 225, 315 for
// 8), since scans, maps and satellite scenes that are not north-up are most often a quarter or a
// half turn off.
std::vector<double> SearchAngles(int rotations);

// The rotation search's order of preference (RegistrationOptions): the usable candidates by
// log10 NFA, strongest (lowest) first, except that candidate 0 (the image as given) goes first
// while its log10 NFA is at least `upright_share` of the strongest one's.
std::vector<size_t> RankByEvidence(const std::vector<double>& log10_nfa, const std::vector<bool>& usable,
                                   double upright_share);

// Why a registration with H `h` and VerificationScore `score` fails `options` (VerifyRegistration's
// message), or "" when it passes.
std::string VerificationFailure(const HomographyResult& h, double score, const VerifyOptions& options);

// Why the rotation search's finalist `chosen`, scored `score`, is not singled out by its matches
// (VerifyOptions::sure_score and distinct_share), or "" when it is.
std::string AmbiguityFailure(double score, const RotationCandidate& chosen, const VerifyOptions& options);

// The rotation search's finalist that `result` came from (the one at result.rotation_deg), or
// null when result.rotations holds none.
const RotationCandidate* KeptFinalist(const PairResult& result);

// Both checks on a registration: its H, and the rotation candidate it came from (KeptFinalist).
std::string VerificationFailure(const PairResult& result, double score, const VerifyOptions& options);


// Image0 turned by angle_deg counter-clockwise (as displayed) about its centre, on a canvas that
// holds all of it (multiples of 90 degrees are exact pixel permutations); *rotated_from_image
// maps image0's pixels to the result's.
Image RotateImage(const Image& image, double angle_deg, Homography* rotated_from_image);

// MatchFeatures over the rotation search: image0 is extracted once per candidate, image1's
// features (extracted from `image1`) are reused; then the refinement when options.refine. The
// result is in image0's own pixels (the winning rotation composed into H, points0 and features0).
PairResult RegisterFeatures(Method& method, const Image& image0, const Image& image1, const Features& features1,
                            const RegistrationOptions& options);
// The same with image1's full-resolution features from `features1`, called at most once and only
// when needed (not when the orientation pass decides the pair without a re-match); its time is
// counted in times.extract1.
PairResult RegisterFeatures(Method& method, const Image& image0, const Image& image1,
                            const std::function<Features()>& features1, const RegistrationOptions& options);

// Extracts image1 once and runs RegisterFeatures.
PairResult RegisterPair(Method& method, const Image& image0, const Image& image1, const RegistrationOptions& options);

// How well a registration is verified by the images themselves: the zero-mean NCC of the two
// images' structure features (align/) under its H, over their overlap less nodata (Image::valid,
// with the band along its edge); the refined score when the refinement ran. Comparable across methods (it ignores the matches); -1 without a
// homography. Unrelated images score about 0, registered map/photo pairs 0.2-0.7.
double VerificationScore(const PairResult& result, const Image& image0, const Image& image1);

// Turns result->homography into a failure (success false, `failure` giving the reason, H kept for
// inspection) when it does not pass `options`; returns its VerificationScore (-1 without H).
double VerifyRegistration(PairResult* result, const Image& image0, const Image& image1,
                          const VerifyOptions& options = {});

// One method of an ensemble ("fastmapglue+sift"), with its own registration options and, when
// known, a source of its features of image1, called only when the member runs (a member the
// early stop skips never asks; empty: extracted from image1).
struct EnsembleMember {
  Method* method = nullptr;
  RegistrationOptions options;
  std::function<Features()> features1;
};

struct EnsembleCandidate {
  std::string method;
  bool success = false;
  int matches = 0, inliers = 0;
  double rotation_deg = 0;
  double score = -1;     // VerificationScore
  int agreeing = 0;      // matches within the member's RANSAC threshold of the final H
  double log10_nfa = 0;  // Log10MatchNfa of `agreeing` of `matches` (0 without H)
  // The sum over the other members that ran of Log10MatchNfa of their matches under this H (0
  // without H): what the other members' matches say about it.
  double cross_log10_nfa = 0;
  // The member's own null: its kept finalist's (RotationCandidate::null_log10_nfa, 0 without a
  // rotation search): how strongly this matcher's matches agree with a wrong H on this pair.
  double null_log10_nfa = 0;
  // What the ensemble ranks members by when they disagree (lower is stronger).
  double Evidence() const { return log10_nfa - null_log10_nfa + cross_log10_nfa; }
  double seconds = 0;
  bool skipped = false;              // not run: an earlier member reached its early stop
  bool refused = false;              // it registered the pair, but its H failed the verification
  std::string failure;               // why it did not succeed (the verification's reason when refused)
  Homography H = Homography::eye();  // the member's registration (meaningful when success)
};

struct EnsembleResult {
  PairResult best;  // the winner's registration (members[0]'s when none succeeded)
  size_t winner = 0;
  std::vector<EnsembleCandidate> candidates;  // one per member, in order
};

// As result.json and eval's saved cells write an ensemble: {"winner": its method, "candidates":
// every field of each, its H as "estimate" (null without success)}; null for fewer than two.
nlohmann::json EnsembleJson(const std::vector<EnsembleCandidate>& candidates, size_t winner);

// Registers the pair with every member (RegisterFeatures, refinement as each member's options
// say) and keeps one registration. A member whose options.verify is set and whose registration
// fails VerifyRegistration is out (`refused`): it cannot stop the others early or be kept, so a
// refused choice falls to the next member. Learned members run first (classical ones with
// `classical_first`): one that reaches its options.stop_nfa is kept and the members after it are
// skipped. Learned first spares SIFT's whole match (0.2-0.4 s on a 500 px pair) where the
// learned member is strong, and left every validation AUC within noise (docs/benchmark.md);
// classical first spares the learned member (about 5x SIFT's cost) where SIFT is strong, as on
// the same-modality windows `register` matches by the hundred. The choice below
// takes the members classical first: when the successful members agree (every two H within
// twice the RANSAC threshold at image0's corners), the first of them in that order is kept, as
// a classical member's sub-pixel keypoints are more precise than the learned model's 8 px
// lattice. When they disagree, ChooseEnsembleWinner (below): the first when it is meaningful and
// the others' H are unsupported by its matches, else the one with the strongest
// EnsembleCandidate::Evidence(): its matches' log10 NFA under its H, corrected by the member's
// own null (its wrong rotation candidates: the learned model's wrong matches cluster, so
// a wrong H collects 50-90 of 700 matches, NFA -100 to -200, which the binomial calls strong) and
// joined by what the other members' matches say about that H. The structure score
// (VerificationScore, still reported) picked the learned member's wrong estimates at large
// rotations. Validation cells in the README (Registration). Candidates are reported in the
// members' order.
EnsembleResult RegisterEnsemble(const std::vector<EnsembleMember>& members, const Image& image0, const Image& image1,
                                bool classical_first = false);

// RegisterEnsemble's choice. `succeeded`: the successful candidates' indices, classical members
// first; `agree`: their H agree. Without a success: 0. When they agree: the first. When they
// disagree:
//   - the first (a classical member when there is one) when its own registration is meaningful
//     (log10 NFA <= kEnsembleFirstMeaningful) and, for every other member, none of the first's
//     matches support its H (cross log10 NFA > kEnsembleMinCrossSupport) and its own evidence
//     net of its null is less than 1 / kEnsembleUnsupportedShare times the first's log10 NFA.
//     Why: the learned model's wrong H on repeated structure is backed by hundreds of its own
//     clustered matches (log10 NFA -150 to -350, beyond its null) but by none of SIFT's
//     independent keypoints, and its clustered matches are not the independent trials the
//     binomial counts; a right learned H either finds some of SIFT's matches agreeing (cross -5
//     to -66 on SRIF Optical-Optical) or, where SIFT's matches are noise (map against photo),
//     out-scores SIFT's chance consensus (log10 NFA -43 to -92 there) by 5x or more;
//   - otherwise the strongest Evidence().
// The constants were chosen on the validation pairs' saved cells (README, Registration); the
// share has little margin there: 0.28 for an Optical-Optical cell where SIFT is right, 0.215 for
// an Optical-Map cell where the learned model is.
constexpr double kEnsembleFirstMeaningful = -40;
constexpr double kEnsembleMinCrossSupport = -5;
constexpr double kEnsembleUnsupportedShare = 0.25;
size_t ChooseEnsembleWinner(const std::vector<EnsembleCandidate>& candidates, const std::vector<size_t>& succeeded,
                            bool agree);

// Refines result->homography.H (which maps `image0` pixels to `image1` pixels: when the images
// given are other resolutions of the ones matched, convert H first) by dense structure alignment;
// records the outcome in result->refinement. Nothing changes when there is no homography.
void RefineRegistration(PairResult* result, const Image& image0, const Image& image1,
                        const RefineHomographyOptions& options = {});

}  // namespace mapglue
