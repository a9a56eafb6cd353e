// The registration stages after the matcher: image rotation, the rotation search and the estimator
// settings, with known answers.
#include "mapglue/pipeline/pipeline.h"

#include <gtest/gtest.h>

#include <iostream>
#include <opencv2/imgproc.hpp>
#include <random>

#include "mapglue/core/error.h"
#include "mapglue/data/dataset.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/mapglue.h"
#include "mapglue/pipeline/model.h"
#include "test_util.h"

namespace mapglue {
namespace {

cv::Mat Noise(int w, int h, uint64_t seed) {
  cv::Mat m(h, w, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(m, cv::RNG::UNIFORM, 0, 256);
  return m;
}

// A generated scene's aerial render warped by T (image0) against its map (image1): the truth
// is T^-1.
struct WarpedPair {
  Image image0, image1;
  Homography truth;
};
WarpedPair ScenePair(uint64_t seed, const Homography& T, bool map_reference) {
  SceneOptions so;
  so.seed = seed;
  const SyntheticScene scene = GenerateScene(so);
  cv::Mat warped;
  cv::warpPerspective(scene.aerial, warped, cv::Mat(T), so.size);
  return {ImageFromRgb(warped), ImageFromRgb(map_reference ? scene.map : scene.aerial), Invert(T)};
}
WarpedPair MapAerialPair(uint64_t seed, const Homography& T) {
  return ScenePair(seed, T, true);
}
// The same aerial render as the reference (a same-modality pair).
WarpedPair AerialPair(uint64_t seed, const Homography& T) {
  return ScenePair(seed, T, false);
}

TEST(RotateImage, QuarterTurnsArePixelPermutations) {
  const Image image = ImageFromRgb(Noise(7, 4, 1));
  for (double angle : {90.0, 180.0, 270.0}) {
    Homography R;
    const Image turned = RotateImage(image, angle, &R);
    const bool swap = angle != 180.0;
    ASSERT_EQ(turned.width(), swap ? 4 : 7) << angle;
    ASSERT_EQ(turned.height(), swap ? 7 : 4) << angle;
    for (int y = 0; y < 4; ++y)
      for (int x = 0; x < 7; ++x) {
        const cv::Point2d q = Project(R, cv::Point2d(x, y));
        const int qx = static_cast<int>(std::lround(q.x)), qy = static_cast<int>(std::lround(q.y));
        ASSERT_NEAR(q.x, qx, 1e-9);
        ASSERT_NEAR(q.y, qy, 1e-9);
        ASSERT_EQ(turned.rgb.at<cv::Vec3b>(qy, qx), image.rgb.at<cv::Vec3b>(y, x)) << angle << " at " << x << "," << y;
      }
  }
  // 90 degrees counter-clockwise as displayed: the top-right pixel goes to the top-left.
  Homography R;
  RotateImage(image, 90, &R);
  const cv::Point2d q = Project(R, cv::Point2d(6, 0));
  EXPECT_NEAR(q.x, 0, 1e-9);
  EXPECT_NEAR(q.y, 0, 1e-9);
}

TEST(RotateImage, OtherAnglesKeepTheWholeImageAndItsCentre) {
  const Image image = ImageFromRgb(Noise(64, 32, 2));
  Homography R;
  const Image turned = RotateImage(image, 45, &R);
  for (const cv::Point2d& c : Corners(image.size())) {
    const cv::Point2d q = Project(R, c);
    EXPECT_GE(q.x, -0.5);
    EXPECT_GE(q.y, -0.5);
    EXPECT_LE(q.x, turned.width() - 0.5);
    EXPECT_LE(q.y, turned.height() - 0.5);
  }
  const cv::Point2d centre = Project(R, cv::Point2d(31.5, 15.5));
  EXPECT_NEAR(centre.x, (turned.width() - 1) / 2.0, 1e-9);
  EXPECT_NEAR(centre.y, (turned.height() - 1) / 2.0, 1e-9);
}

TEST(RegistrationOptions, RejectsBadRotationCounts) {
  for (int n : {0, 3, 5, 16, -1}) {
    RegistrationOptions o;
    o.rotations = n;
    EXPECT_THROW(o.Check(), Error) << n;
  }
  RegistrationOptions o;
  o.ransac.sampler = "lo";
  EXPECT_THROW(o.Check(), Error);
}

TEST(RotationSearch, TriesTheQuarterTurnsFirst) {
  EXPECT_EQ(SearchAngles(1), (std::vector<double>{0}));
  EXPECT_EQ(SearchAngles(2), (std::vector<double>{0, 180}));
  EXPECT_EQ(SearchAngles(4), (std::vector<double>{0, 90, 180, 270}));
  EXPECT_EQ(SearchAngles(8), (std::vector<double>{0, 90, 180, 270, 45, 135, 225, 315}));
  EXPECT_THROW(SearchAngles(0), Error);
}

// The shipped model at 1024 keypoints, with or without its fine matching head.
std::unique_ptr<Method> ShippedModel(bool fine_matching = true) {
  MethodOptions mo;
  mo.max_keypoints = 1024;
  mo.fine_matching = fine_matching;
  return MakeMethod("fastmapglue", mo);
}

// The demo's kind of scene: the aerial render turned by 180 degrees (plus a small rotation)
// against the map. The learned model is not rotation invariant: N = 1 misses it, N = 4 finds it.
TEST(RotationSearch, RecoversAHalfTurnThatOneCandidateMisses) {
  if (DefaultModelPath("fastmapglue").empty()) GTEST_SKIP() << "weights/fastmapglue.safetensors is absent; skipped";
  const auto [image0, image1, truth] = MapAerialPair(3, SimilarityAboutCentre({640, 480}, 183, 1.0, 4, -3));
  auto method = ShippedModel();
  RegistrationOptions one;
  const PairResult plain = RegisterPair(*method, image0, image1, one);
  const double plain_error = plain.homography.success ? MeanCornerError(plain.homography.H, truth, image0.size()) : 1e9;
  RegistrationOptions four;
  four.rotations = 4;
  const PairResult searched = RegisterPair(*method, image0, image1, four);
  ASSERT_TRUE(searched.homography.success) << searched.homography.failure;
  const double error = MeanCornerError(searched.homography.H, truth, image0.size());
  EXPECT_GT(plain_error, 20) << "one candidate should miss a half turn";
  EXPECT_LT(error, 5) << "inliers " << searched.homography.num_inliers;
  EXPECT_EQ(searched.rotation_deg, 180);
  ASSERT_EQ(searched.rotations.size(), 4u);
  // The result is in image0's own pixels: the inlier points map onto their partners by H.
  for (size_t i = 0; i < searched.points0.size(); ++i) {
    if (!searched.homography.inliers[i]) continue;
    const cv::Point2d d =
        Project(searched.homography.H, cv::Point2d(searched.points0[i])) - cv::Point2d(searched.points1[i]);
    EXPECT_LT(std::hypot(d.x, d.y), 3.0);
  }
}

// Every candidate's own estimate is reported in image0's pixels, with the NFA of its matches; the
// early stop ends the search at the first candidate that reaches it. SIFT is rotation invariant,
// so on an aerial image against its own turned copy every rotation finds the truth. The
// candidates come in SearchAngles' order.
TEST(RotationSearch, CandidatesCarryTheirEstimateAndTheSearchStopsAtAStrongOne) {
  const auto [image0, image1, truth] = AerialPair(11, SimilarityAboutCentre(SceneOptions{}.size, 20, 0.95, 6, -4));
  auto sift = MakeMethod("sift", MethodOptions{});
  RegistrationOptions all;
  all.rotations = 8;
  const PairResult full = RegisterPair(*sift, image0, image1, all);
  ASSERT_EQ(full.rotations.size(), 8u);
  for (size_t k = 0; k < full.rotations.size(); ++k) EXPECT_EQ(full.rotations[k].angle_deg, SearchAngles(8)[k]) << k;
  for (const RotationCandidate& c : full.rotations) {
    ASSERT_TRUE(c.success) << c.angle_deg;
    EXPECT_LT(MeanCornerError(c.H, truth, image0.size()), 2.0) << c.angle_deg;
    EXPECT_GE(c.agreeing, c.inliers / 2) << c.angle_deg;
    EXPECT_LT(c.log10_nfa, -50) << c.angle_deg;
  }
  RegistrationOptions early = all;
  early.stop_nfa = -50;
  const PairResult stopped = RegisterPair(*sift, image0, image1, early);
  ASSERT_EQ(stopped.rotations.size(), 1u);
  ASSERT_TRUE(stopped.homography.success);
  EXPECT_LT(MeanCornerError(stopped.homography.H, truth, image0.size()), 2.0);
  // A bar no candidate reaches tries them all.
  early.stop_nfa = -1e6;
  EXPECT_EQ(RegisterPair(*sift, image0, image1, early).rotations.size(), 8u);
  early.stop_nfa = 1;
  EXPECT_THROW(early.Check(), Error);
}

TEST(RotationSearch, ImageOnesFullFeaturesAreExtractedOnlyForARematch) {
  const auto [image0, image1, truth] = AerialPair(11, SimilarityAboutCentre(SceneOptions{}.size, 20, 0.95, 6, -4));
  auto sift = MakeMethod("sift", MethodOptions{});
  RegistrationOptions o;
  o.rotations = 4;
  o.rematch = 1;  // with the orientation pass at half size
  int calls = 0;
  const std::function<Features()> source = [&] {
    ++calls;
    return sift->extractor().Extract(image1);
  };
  // Strong at the pass: no re-match, image1 never extracted at full size.
  o.stop_nfa = -20;
  PairResult r = RegisterFeatures(*sift, image0, image1, source, o);
  ASSERT_TRUE(r.homography.success);
  EXPECT_EQ(r.rematch.tried, 0);
  EXPECT_EQ(calls, 0);
  EXPECT_LT(MeanCornerError(r.homography.H, truth, image0.size()), 4.0);
  EXPECT_EQ(r.features1.image_size, image1.size());  // the pass's features, in image1's pixels
  // No early stop: the finalist is re-matched, and image1 extracted once for it.
  o.stop_nfa = 0;
  r = RegisterFeatures(*sift, image0, image1, source, o);
  ASSERT_TRUE(r.homography.success);
  EXPECT_EQ(r.rematch.tried, 1);
  EXPECT_EQ(calls, 1);
  EXPECT_LT(MeanCornerError(r.homography.H, truth, image0.size()), 2.0);
  // SIFT finds the same H at every angle: the first finalist verifies, the others are the same
  // answer and are passed over.
  int finalists = 0;
  for (const RotationCandidate& c : r.rotations) finalists += c.finalist;
  EXPECT_EQ(r.rotations.size(), 4u);
  EXPECT_EQ(finalists, 1);
}

// A real pair at 640 px with its source turned by T = SimilarityAboutCentre(angle, scale, tx, ty):
// image0 is the turned source, image1 the target, truth maps image0's pixels to image1's.
struct TurnedPair {
  Image image0, image1;
  Homography truth;
};
TurnedPair TurnPair(const ImagePair& pair, double angle_deg, double scale, double tx, double ty) {
  LoadOptions lo;
  lo.max_side = 640;
  const Image source = LoadImage(pair.path0, lo), target = LoadImage(pair.path1, lo);
  const Homography T = SimilarityAboutCentre(source.size(), angle_deg, scale, tx, ty);
  cv::Mat warped;
  cv::warpPerspective(source.rgb, warped, cv::Mat(T), source.size());
  return {ImageFromRgb(warped), target,
          Normalize(target.from_original * pair.H_1_from_0 * Invert(source.from_original) * Invert(T))};
}

TEST(RefinePoints, MoreMatchesLandWithin3PxOnRealNirVisiblePairs) {
  // NIR-VIS-RS training pairs, whose truth is exact by construction, turned 12 deg and scaled
  // 0.95. The lattice keypoints put a match up to about 5 px off. Two refinements move the points
  // and stack: the descriptor-peak refinement (MatchFeatures' last argument; image1's points) and
  // the model's fine matching head (inside MatchFeatures when the model has one; read both ways,
  // it moves both images' points). The same keypoints and
  // matches are scored four ways: neither, descriptor peak alone, fine head alone, both.
  MAPGLUE_REQUIRE_SHARED(nirvis, "nir-vis-rs");
  if (DefaultModelPath("fastmapglue").empty()) GTEST_SKIP() << "weights/fastmapglue.safetensors is absent; skipped";
  Dataset ds = SelectPairs(OpenDataset("nirvis:" + nirvis), "10,20,25,30");
  auto method = ShippedModel();
  auto coarse = ShippedModel(/*fine_matching=*/false);
  int plain = 0, peak = 0, fine = 0, both = 0;
  for (const ImagePair& pair : ds.pairs) {
    const auto [image0, target, truth] = TurnPair(pair, 12, 0.95, 10, -8);
    const Features f0 = method->extractor().Extract(image0), f1 = method->extractor().Extract(target);
    ASSERT_FALSE(f1.dense.empty());
    ASSERT_FALSE(f1.fine.empty()) << "the shipped model has a fine matching head";
    Features c0 = f0, c1 = f1;  // the same keypoints and descriptors without the fine maps
    c0.fine = cv::Mat(), c1.fine = cv::Mat();
    const PairResult a = MatchFeatures(*coarse, c0, c1, RegistrationRansac(), false);
    const PairResult b = MatchFeatures(*coarse, c0, c1, RegistrationRansac(), true);
    const PairResult c = MatchFeatures(*method, f0, f1, RegistrationRansac(), false);
    const PairResult d = MatchFeatures(*method, f0, f1, RegistrationRansac(), true);
    ASSERT_EQ(a.points1.size(), b.points1.size());
    ASSERT_EQ(a.points1.size(), c.points1.size());
    ASSERT_EQ(a.points1.size(), d.points1.size());
    EXPECT_EQ(a.points0, b.points0) << "the descriptor peak moves image1's points only";
    EXPECT_NE(a.points0, c.points0) << "the fine head, read both ways, moves image0's points too";
    EXPECT_FALSE(a.points_refined);
    ASSERT_TRUE(b.points_refined);
    EXPECT_GT(b.point_refinement.refined, 0);
    EXPECT_GT(b.point_refinement.mean_move, 0.0);
    EXPECT_LE(b.point_refinement.mean_move, 8 * std::sqrt(2.0));  // at most one cell in x and in y
    const auto within = [&](const PairResult& r) { return CountBelow(ReprojectionErrors(truth, r.points0, r.points1), 3.0); };
    const int ca = within(a), cb = within(b), cc = within(c), cd = within(d);
    std::cout << pair.name << ": " << ca << " plain, " << cb << " peak, " << cc << " fine, " << cd << " both, of "
              << a.points1.size() << " matches within 3 px\n";
    plain += ca, peak += cb, fine += cc, both += cd;
  }
  EXPECT_GT(peak, 1.1 * plain) << plain << " -> " << peak;
  EXPECT_GT(fine, plain) << plain << " -> " << fine;
  EXPECT_GT(both, fine) << "the descriptor peak still adds on top of the fine head: " << fine << " -> " << both;
}

// Re-matching under the estimate on real map/photo pairs (SRIF Optical-Map, training range) that
// the protocol's Normal level turns by 30-40 degrees and scales: the first pass of the shipped model
// is rough there, the pass on image0 warped by its H (an aligned pair) lands closer, and the result
// stays in image0's own pixels. (With the shipped detector's keypoints on one 8 px lattice, an
// aligned pass matches lattice point to lattice point: it corrects what is off by half a cell or
// more and leaves the rest to the structure refinement.)
TEST(Rematch, AlignedSecondPassLandsCloserOnTurnedRealPairs) {
  MAPGLUE_REQUIRE_SHARED(srif, "srif/Optical-Map");
  if (DefaultModelPath("fastmapglue").empty()) GTEST_SKIP() << "weights/fastmapglue.safetensors is absent; skipped";
  Dataset ds = SelectPairs(OpenDataset("srif:" + srif), "10,20,30");
  auto method = ShippedModel();
  RegistrationOptions plain;
  plain.ransac = RegistrationRansac();
  plain.refine = true;
  RegistrationOptions again = plain;
  again.rematch = 1;
  double sum_plain = 0, sum_again = 0;
  int kept = 0, n = 0;
  for (const ImagePair& pair : ds.pairs) {
    const auto [image0, map, truth] = TurnPair(pair, 30 + 5 * n, 0.85, 25, -15);
    const PairResult a = RegisterPair(*method, image0, map, plain);
    const PairResult b = RegisterPair(*method, image0, map, again);
    ASSERT_TRUE(b.homography.success) << pair.name << ": " << b.homography.failure;
    const double ea = a.homography.success ? MeanCornerError(a.homography.H, truth, image0.size()) : 100;
    const double eb = MeanCornerError(b.homography.H, truth, image0.size());
    std::cout << pair.name << ": corner error " << ea << " px in one pass, " << eb << " px re-matched ("
              << b.rematch.kept << " of " << b.rematch.tried << " kept, log10 NFA " << b.rematch.log10_nfa_before
              << " -> " << b.rematch.log10_nfa_after << ")\n";
    EXPECT_EQ(b.rematch.tried, 1);
    if (b.rematch.kept) {
      EXPECT_LT(b.rematch.log10_nfa_after, 1.5 * b.rematch.log10_nfa_before) << pair.name;
    }
    EXPECT_LT(eb, ea + 0.5) << pair.name << ": the re-match made it worse";
    kept += b.rematch.kept;
    sum_plain += std::min(ea, 100.0), sum_again += eb, ++n;
    // In image0's own pixels: the inliers map onto their partners by H (the truth is itself about
    // 2 px off on this group).
    int close = 0, inliers = 0;
    for (size_t i = 0; i < b.points0.size(); ++i) {
      if (!b.homography.inliers[i]) continue;
      ++inliers;
      const cv::Point2d d = Project(truth, cv::Point2d(b.points0[i])) - cv::Point2d(b.points1[i]);
      close += std::hypot(d.x, d.y) < 8;
    }
    EXPECT_GT(close, 0.75 * inliers) << pair.name;  // 113 of 144 on pair 10 with stage 5 at temperature 0.05
  }
  EXPECT_GE(kept, 2);
  // Measured with the shipped model (1,024 keypoints, refinement on): 7.2 / 2.8 / 2.8 px in one
  // pass, 7.1 / 2.9 / 2.5 re-matched, the log10 NFA -183 / -237 / -96 before the re-match and
  // -428 / -771 / -394 after. With the structure refinement reading turned pairs correctly the
  // single pass is already within 3 px on two pairs, so the re-match's gain is its evidence: no
  // pair may get worse by 0.5 px, the sum may not grow, and a kept pass must make the matches'
  // agreement at least 1.5 times as strong (in log10 NFA).
  EXPECT_LT(sum_again, sum_plain + 0.5);
  EXPECT_LT(sum_again / n, 7.5);
}

// An ensemble keeps the verified registration: on a map/aerial pair SIFT finds no homography (or a
// wrong one, which the images do not support) and the learned model does, in either order.
TEST(Ensemble, KeepsTheRegistrationTheImagesVerify) {
  if (DefaultModelPath("fastmapglue").empty()) GTEST_SKIP() << "weights/fastmapglue.safetensors is absent; skipped";
  const auto [image0, image1, truth] = MapAerialPair(5, SimilarityAboutCentre({640, 480}, 12, 1.03, 10, -6));
  MethodOptions mo;
  mo.max_keypoints = 1024;
  auto learned = MakeMethod("fastmapglue", mo), sift = MakeMethod("sift", mo);
  RegistrationOptions o;
  o.refine = true;
  for (const bool learned_first : {false, true}) {
    std::vector<EnsembleMember> members{{sift.get(), o, nullptr}, {learned.get(), o, nullptr}};
    if (learned_first) std::swap(members[0], members[1]);
    const EnsembleResult e = RegisterEnsemble(members, image0, image1);
    ASSERT_EQ(e.candidates.size(), 2u);
    EXPECT_EQ(e.candidates[e.winner].method, "fastmapglue");
    ASSERT_TRUE(e.best.homography.success);
    EXPECT_LT(MeanCornerError(e.best.homography.H, truth, image0.size()), 5.0);
    const EnsembleCandidate& other = e.candidates[1 - e.winner];
    EXPECT_LT(other.score, e.candidates[e.winner].score);
    EXPECT_GT(e.candidates[e.winner].score, 0.2);
    if (other.success) {
      EXPECT_LT(e.candidates[e.winner].log10_nfa, other.log10_nfa);
    }
  }
}

// The choice between disagreeing members, on candidates shaped like SRIF Optical-Optical
// validation cells (`result.json` numbers): SIFT first in run order, fastmapglue second.
TEST(Ensemble, ChoiceKeepsAMeaningfulClassicalAnswerOverAnUnsupportedLearnedOne) {
  auto candidate = [](const char* method, double nfa, double null_nfa, double cross) {
    EnsembleCandidate c;
    c.method = method;
    c.success = true;
    c.log10_nfa = nfa;
    c.null_log10_nfa = null_nfa;
    c.cross_log10_nfa = cross;
    return c;
  };
  // Optical-Optical pair 124: the learned H (repeated structure) has 131 of 441 of its matches
  // but none of SIFT's; -101 is more than a quarter of its -346 + 49.
  const std::vector<EnsembleCandidate> alias{candidate("sift", -101, 0, -5), candidate("fastmapglue", -346, -49, -2)};
  EXPECT_LT(alias[1].Evidence(), alias[0].Evidence());  // the evidence alone picks the alias
  EXPECT_EQ(ChooseEnsembleWinner(alias, {0, 1}, false), 0u);
  // Pair 133: SIFT's estimate is weak (not meaningful), the learned one is backed by SIFT's matches.
  const std::vector<EnsembleCandidate> right{candidate("sift", -34, -34, 0), candidate("fastmapglue", -672, -104, -21)};
  EXPECT_EQ(ChooseEnsembleWinner(right, {0, 1}, false), 1u);
  // A meaningful SIFT answer does not veto a learned H that SIFT's matches support: evidence decides.
  const std::vector<EnsembleCandidate> supported{candidate("sift", -60, 0, -3),
                                                 candidate("fastmapglue", -300, -50, -30)};
  EXPECT_EQ(ChooseEnsembleWinner(supported, {0, 1}, false), 1u);
  // Optical-Map pair 121: SIFT's matches are noise, and their chance consensus (-92) is far below
  // the learned model's unsupported but right answer (-820, null -35).
  const std::vector<EnsembleCandidate> map{candidate("sift", -92, 0, 0), candidate("fastmapglue", -820, -35, 0)};
  EXPECT_EQ(ChooseEnsembleWinner(map, {0, 1}, false), 1u);
  // The bars: meaningful inclusive, support strict, the share inclusive.
  EXPECT_EQ(ChooseEnsembleWinner({candidate("sift", kEnsembleFirstMeaningful, 0, 0),
                                  candidate("fastmapglue", kEnsembleFirstMeaningful / kEnsembleUnsupportedShare, 0,
                                            kEnsembleMinCrossSupport + 0.5)},
                                 {0, 1}, false),
            0u);
  EXPECT_EQ(
      ChooseEnsembleWinner(
          {candidate("sift", kEnsembleFirstMeaningful + 1, 0, 0), candidate("fastmapglue", -100, 0, 0)}, {0, 1}, false),
      1u);
  EXPECT_EQ(ChooseEnsembleWinner({candidate("sift", -50, 0, 0), candidate("fastmapglue", -201, 0, 0)}, {0, 1}, false),
            1u);
  // Agreeing members keep the first; a single success is kept; none: the first member.
  EXPECT_EQ(ChooseEnsembleWinner(right, {0, 1}, true), 0u);
  EXPECT_EQ(ChooseEnsembleWinner(right, {1}, false), 1u);
  EXPECT_EQ(ChooseEnsembleWinner(right, {}, false), 0u);
}

// Members that agree: both find the shift of an aerial image against its own turned copy. The
// ensemble keeps the classical one (sub-pixel keypoints), whatever the order given; each H is
// supported by the other member's matches; the learned member's wrong rotation candidates give
// its null (the strongest NFA of an H that is not its answer), weaker than its answer.
TEST(Ensemble, AgreeingMembersKeepTheClassicalOneAndSupportEachOther) {
  if (DefaultModelPath("fastmapglue").empty()) GTEST_SKIP() << "weights/fastmapglue.safetensors is absent; skipped";
  const auto [image0, image1, truth] = AerialPair(11, SimilarityAboutCentre(SceneOptions{}.size, 10, 1.0, 6, -4));
  MethodOptions mo;
  mo.max_keypoints = 1024;
  auto learned = MakeMethod("fastmapglue", mo), sift = MakeMethod("sift", mo);
  RegistrationOptions learned_options, sift_options;
  learned_options.rotations = 4;
  std::vector<EnsembleMember> members{{learned.get(), learned_options, nullptr}, {sift.get(), sift_options, nullptr}};
  const EnsembleResult e = RegisterEnsemble(members, image0, image1);
  ASSERT_EQ(e.candidates.size(), 2u);
  for (const EnsembleCandidate& c : e.candidates) {
    ASSERT_TRUE(c.success) << c.method;
    EXPECT_FALSE(c.skipped) << c.method;
    EXPECT_LT(c.cross_log10_nfa, -10) << c.method << ": the other member's matches support its H";
  }
  EXPECT_EQ(e.candidates[e.winner].method, "sift");
  EXPECT_LT(MeanCornerError(e.best.homography.H, truth, image0.size()), 1.0);
  const EnsembleCandidate& l = e.candidates[0];
  EXPECT_EQ(e.best.rotations.size(), 1u);
  EXPECT_LE(l.null_log10_nfa, 0);
  EXPECT_LT(l.log10_nfa, l.null_log10_nfa - 10) << "the answer stands out from the wrong rotations";
  EXPECT_EQ(e.candidates[1].null_log10_nfa, 0) << "SIFT searches one rotation: no null";
}

// A real pair where the members disagree: NIR-VIS-RS validation position 60 (Desert/pair4), its
// NIR image turned by 120 degrees. The learned model, not rotation invariant and searching one
// rotation, returns a wrong homography from hundreds of matches; SIFT's few dozen agree with the
// right one. The ensemble must keep SIFT's.
TEST(Ensemble, KeepsTheMemberWhoseMatchesAgreeOnARealPair) {
  if (DefaultModelPath("fastmapglue").empty()) GTEST_SKIP() << "weights/fastmapglue.safetensors is absent; skipped";
  MAPGLUE_REQUIRE_SHARED(dir, "nir-vis-rs");
  const Dataset ds = SelectPairs(OpenDataset("nirvis:" + dir), "60");
  ASSERT_EQ(ds.pairs.size(), 1u);
  const ImagePair& pair = ds.pairs[0];
  const Image nir = LoadImage(pair.path0), image1 = LoadImage(pair.path1);
  const Homography turn = SimilarityAboutCentre(nir.size(), 120, 1.0, 0, 0);
  cv::Mat turned;
  cv::warpPerspective(nir.rgb, turned, cv::Mat(turn), nir.size());
  const Image image0 = ImageFromRgb(turned);
  const Homography truth = pair.H_1_from_0 * Invert(turn);
  MethodOptions mo;
  mo.max_keypoints = 1024;
  auto learned = MakeMethod("fastmapglue", mo), sift = MakeMethod("sift", mo);
  RegistrationOptions o;
  o.ransac.model = "affine";
  o.ransac.threshold = 5;
  const std::vector<EnsembleMember> members{{learned.get(), o, nullptr}, {sift.get(), o, nullptr}};
  const EnsembleResult e = RegisterEnsemble(members, image0, image1);
  ASSERT_EQ(e.candidates.size(), 2u);
  for (const auto& c : e.candidates)
    std::cout << "[ensemble] " << c.method << ": " << c.agreeing << " of " << c.matches << " agree, log10 NFA "
              << c.log10_nfa << ", structure score " << c.score << "\n";
  EXPECT_EQ(e.candidates[e.winner].method, "sift");
  ASSERT_TRUE(e.best.homography.success) << e.best.homography.failure;
  EXPECT_LT(MeanCornerError(e.best.homography.H, truth, image0.size()), 3.0);
  EXPECT_FALSE(e.candidates[0].skipped || e.candidates[1].skipped);

  // With the early stop the learned member runs first. A bar it does not reach runs SIFT as well,
  // and the answer is SIFT's, as above.
  std::vector<EnsembleMember> stopping = members;
  for (auto& m : stopping) m.options.stop_nfa = e.candidates[1].log10_nfa / 2;
  const EnsembleResult both = RegisterEnsemble(stopping, image0, image1);
  ASSERT_EQ(both.candidates.size(), 2u);
  EXPECT_FALSE(both.candidates[0].skipped || both.candidates[1].skipped);
  EXPECT_EQ(both.winner, 1u);
  EXPECT_LT(MeanCornerError(both.best.homography.H, e.best.homography.H, image0.size()), 1e-6);
  // A bar its wrong answer reaches ends the ensemble there, SIFT skipped...
  for (auto& m : stopping) m.options.stop_nfa = e.candidates[0].log10_nfa / 2;
  const EnsembleResult stopped = RegisterEnsemble(stopping, image0, image1);
  EXPECT_FALSE(stopped.candidates[0].skipped);
  EXPECT_TRUE(stopped.candidates[1].skipped);
  EXPECT_EQ(stopped.winner, 0u);
  // ...unless the verification refuses that answer, as match's default does: then it cannot
  // stop the others, and SIFT's is kept.
  for (auto& m : stopping) m.options.verify = true;
  const EnsembleResult verified = RegisterEnsemble(stopping, image0, image1);
  EXPECT_TRUE(verified.candidates[0].refused);
  EXPECT_NE(verified.candidates[0].failure.find("not verified"), std::string::npos) << verified.candidates[0].failure;
  EXPECT_TRUE(verified.candidates[1].failure.empty()) << verified.candidates[1].failure;
  EXPECT_FALSE(verified.candidates[1].skipped);
  EXPECT_EQ(verified.winner, 1u);
  ASSERT_TRUE(verified.best.homography.success);
  EXPECT_LT(MeanCornerError(verified.best.homography.H, truth, image0.size()), 3.0);
}

TEST(Ensemble, VerificationScoreSeparatesRightFromWrong) {
  SceneOptions so;
  so.seed = 6;
  const SyntheticScene scene = GenerateScene(so);
  const Image map = ImageFromRgb(scene.map), aerial = ImageFromRgb(scene.aerial);
  PairResult r;
  r.homography.success = true;
  r.homography.H = Homography::eye();
  const double right = VerificationScore(r, aerial, map);
  r.homography.H = SimilarityAboutCentre(so.size, 90, 1.0, 0, 0);
  const double wrong = VerificationScore(r, aerial, map);
  EXPECT_GT(right, 0.2);
  EXPECT_LT(std::abs(wrong), 0.1);
  r.homography.success = false;
  EXPECT_EQ(VerificationScore(r, aerial, map), -1);
}

TEST(Verify, EmptyAndUnrelatedPairsCannotReportASuccess) {
  // Whatever RANSAC returns for them, black against black, black against a scene and two
  // unrelated scenes fail verification with a reason; the registered pair passes.
  const auto [warped, map, truth] = MapAerialPair(8, SimilarityAboutCentre({640, 480}, 10, 1.0, 5, 5));
  SceneOptions other;
  other.seed = 9;
  const Image unrelated = ImageFromRgb(GenerateScene(other).map);
  const Image black = ImageFromRgb(cv::Mat(480, 640, CV_8UC3, cv::Scalar::all(0)));
  auto fake = [](const Homography& h, int inliers) {
    PairResult r;
    r.homography.success = true;
    r.homography.H = h;
    r.homography.num_inliers = inliers;
    return r;
  };
  for (const auto& [a, b] :
       {std::make_pair(&black, &black), std::make_pair(&black, &map), std::make_pair(&unrelated, &map)}) {
    PairResult r = fake(truth, 40);
    VerifyRegistration(&r, *a, *b);
    EXPECT_FALSE(r.homography.success);
    EXPECT_NE(r.homography.failure.find("not verified"), std::string::npos) << r.homography.failure;
  }
  PairResult few = fake(truth, 7);
  VerifyRegistration(&few, warped, map);
  EXPECT_FALSE(few.homography.success);
  PairResult good = fake(truth, 40);
  EXPECT_GT(VerifyRegistration(&good, warped, map), 0.2);
  EXPECT_TRUE(good.homography.success) << good.homography.failure;
}

TEST(Verify, AMarginalScoreNeedsMatchesThatSingleOutItsOrientation) {
  // The numbers of the asset pair map-visible L2/R2's false success: a finalist at 180 deg with
  // log10 NFA -21.4 after its re-match, another orientation's H backed at -37.5 in the pass, a
  // structure NCC of 0.070.
  RotationCandidate c;
  c.angle_deg = 180;
  c.finalist = true;
  c.final_log10_nfa = -21.4;
  c.null_log10_nfa = -37.5;
  const VerifyOptions o;
  const std::string refused = AmbiguityFailure(0.070, c, o);
  EXPECT_NE(refused.find("another orientation"), std::string::npos) << refused;
  EXPECT_NE(refused.find("-21.4"), std::string::npos) << refused;
  EXPECT_EQ(AmbiguityFailure(0.2, c, o), "");  // the images agree clearly
  c.final_log10_nfa = -76;                     // 2.03x its null
  EXPECT_EQ(AmbiguityFailure(0.070, c, o), "");
  c.final_log10_nfa = -74;  // 1.97x
  EXPECT_NE(AmbiguityFailure(0.070, c, o), "");
  c.null_log10_nfa = 0;  // no other orientation found an H
  EXPECT_EQ(AmbiguityFailure(0.070, c, o), "");

  // Through VerifyRegistration: the rule applies to the finalist the result came from.
  const auto [warped, map, truth] = MapAerialPair(8, SimilarityAboutCentre({640, 480}, 10, 1.0, 5, 5));
  PairResult r;
  r.homography.success = true;
  r.homography.H = truth;
  r.homography.num_inliers = 40;
  const double score = VerificationScore(r, warped, map);
  ASSERT_GT(score, 0.2);
  VerifyOptions strict;
  strict.sure_score = score + 0.1;  // this pair's clear score counts as marginal
  c.angle_deg = 90;
  c.null_log10_nfa = -37.5;
  r.rotation_deg = 90;
  r.rotations = {c};
  PairResult ambiguous = r;
  VerifyRegistration(&ambiguous, warped, map, strict);
  EXPECT_FALSE(ambiguous.homography.success);
  EXPECT_NE(ambiguous.homography.failure.find("another orientation"), std::string::npos);
  PairResult clear = r;  // the same under the default bar
  VerifyRegistration(&clear, warped, map);
  EXPECT_TRUE(clear.homography.success) << clear.homography.failure;
  PairResult other = r;  // the rule reads the candidate the result came from, not another one
  other.rotation_deg = 0;
  VerifyRegistration(&other, warped, map, strict);
  EXPECT_TRUE(other.homography.success) << other.homography.failure;
}

TEST(Refinement, RegisterPairRefinesAndReportsIt) {
  // SIFT on a same-modality pair (the aerial render against another exposure of itself), with the
  // refinement on: it runs, keeps the estimate within a pixel of the truth, and says what it did.
  SceneOptions so;
  so.seed = 7;
  const SyntheticScene scene = GenerateScene(so);
  const Homography T = SimilarityAboutCentre(so.size, 25, 0.95, -8, 5);
  cv::Mat warped, other;
  cv::warpPerspective(scene.aerial, warped, cv::Mat(T), so.size);
  scene.aerial.convertTo(other, -1, 0.7, 40);
  const Image image0 = ImageFromRgb(warped), image1 = ImageFromRgb(other);
  auto sift = MakeMethod("sift");
  RegistrationOptions o;
  o.refine = true;
  const PairResult r = RegisterPair(*sift, image0, image1, o);
  ASSERT_TRUE(r.homography.success);
  EXPECT_TRUE(r.refined);
  EXPECT_LT(MeanCornerError(r.homography.H, Invert(T), image0.size()), 1.0);
  if (r.refinement.accepted) {
    EXPECT_GE(r.refinement.score_after, r.refinement.score_before);
  } else {
    EXPECT_FALSE(r.refinement.reason.empty());
  }
  RegistrationOptions bad;
  bad.refine_options.max_iterations = 0;
  EXPECT_THROW(bad.Check(), Error);
}

}  // namespace
}  // namespace mapglue
