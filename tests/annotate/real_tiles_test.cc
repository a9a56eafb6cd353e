// The annotation tools on real imagery: tile pairs cut from SRIF Optical-Map validation pairs
// (electronic map against satellite photo) and from a NIR-VIS-RS validation pair, whose ground
// truth is exact by construction. What is tested does not lean on the SRIF ground truth, which is
// about 2 px off (../shared/data/README.md): refinement from different starts must reach the same
// homographies, validation must keep the same tiles, and a tile moved 5 px off its refined pose,
// or paired with the wrong reference tile, must be rejected.
#include <gtest/gtest.h>

#include <algorithm>
#include <iostream>
#include <opencv2/imgproc.hpp>
#include <random>
#include <string>
#include <vector>

#include "mapglue/annotate/refine.h"
#include "mapglue/annotate/tiling.h"
#include "mapglue/annotate/validate.h"
#include "mapglue/data/dataset.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/io/image.h"
#include "test_util.h"

namespace mapglue {
namespace {

struct TileScene {
  cv::Mat src, ref;
  Homography H = Homography::eye();  // ref from src
  std::vector<TilePlan> plans;       // the cells inside the reference, without empty pixels
};

std::vector<TilePlan> UsablePlans(const TileScene& s, int tile, int stride) {
  TileOptions o;
  o.tile_size = tile;
  o.stride = stride;
  std::vector<TilePlan> out;
  for (const auto& p : PlanTiles(s.src.size(), s.ref.size(), s.H, o))
    if (p.inside && EmptyFraction(s.ref(p.ref_rect), 0) < 0.01) out.push_back(p);
  return out;
}

// A 3 x 3 mosaic of SRIF Optical-Map pairs 121-129: the source is the maps, the reference the
// photos turned 3 deg about the mosaic's centre (the pairs' ground truth is the identity).
TileScene SrifMosaic(const std::string& dir) {
  const Dataset ds = SelectPairs(OpenDataset("srif:" + dir + "/Optical-Map"), "121-129");
  EXPECT_EQ(ds.pairs.size(), 9u);
  TileScene s;
  const int side = 400;
  cv::Mat photos(3 * side, 3 * side, CV_8UC3), maps(3 * side, 3 * side, CV_8UC3);
  for (int i = 0; i < 9; ++i) {
    const cv::Rect at((i % 3) * side, (i / 3) * side, side, side);
    LoadImage(ds.pairs[i].path0).rgb.copyTo(photos(at));
    LoadImage(ds.pairs[i].path1).rgb.copyTo(maps(at));
  }
  const double a = 3.0 * CV_PI / 180.0, c = 1.5 * side;
  s.H = Normalize(Translation(c, c) * Homography(std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a), 0, 0, 0, 1) *
                  Translation(-c, -c));
  s.src = maps;
  cv::warpPerspective(photos, s.ref, cv::Mat(s.H), photos.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  s.plans = UsablePlans(s, 256, 192);
  return s;
}

// NIR-VIS-RS position 69 (Mountain/pair5): the visible image is the source, the warped NIR image the
// reference, the pair's exact ground truth the homography.
TileScene NirVisPair(const std::string& dir) {
  const Dataset ds = SelectPairs(OpenDataset("nirvis:" + dir), "69");
  EXPECT_EQ(ds.pairs.size(), 1u);
  TileScene s;
  s.src = LoadImage(ds.pairs[0].path0).rgb;
  s.ref = LoadImage(ds.pairs[0].path1).rgb;
  s.H = ds.pairs[0].H_1_from_0;
  s.plans = UsablePlans(s, 192, 96);
  return s;
}

struct TileOutcome {
  std::vector<bool> kept;          // per start
  std::vector<Homography> H;       // refined, per start
  double spread_px = 0;            // largest corner distance between the refined Hs of kept starts
  double from_truth_px = 0;        // start 0's refined H against the scene's tile homography
  bool off5_rejected = false;      // start 0's refined H moved 5 px, validated
  bool mismatch_rejected = false;  // another cell's reference tile, validated at this H
  std::vector<bool> refined;       // per start
  ValidationResult valid, off5, mismatch;
};

TileOutcome Run(const TileScene& s, size_t which, const RefineOptions& refine, const ValidateOptions& validate,
                uint64_t seed) {
  const TilePlan& p = s.plans[which];
  const cv::Mat L = s.src(p.src_rect), R = s.ref(p.ref_rect);
  std::mt19937_64 rng(seed);
  TileOutcome o;
  for (double px : {0.0, 2.5, 5.0}) {
    const Homography start = px > 0 ? test::PerturbCorners(p.H_tile, L.size(), px, rng) : p.H_tile;
    const RefineResult r = RefineTile(L, R, start, refine);
    const ValidationResult v = r.success ? ValidateTile(L, R, r.H, refine, validate, &p.H_tile) : ValidationResult{};
    if (o.H.empty()) o.valid = v;
    o.kept.push_back(r.success && v.accepted);
    o.refined.push_back(r.success);
    o.H.push_back(r.H);
  }
  for (size_t i = 0; i < o.H.size(); ++i)
    for (size_t j = i + 1; j < o.H.size(); ++j)
      if (o.refined[i] && o.refined[j]) o.spread_px = std::max(o.spread_px, MeanCornerError(o.H[i], o.H[j], L.size()));
  o.from_truth_px = MeanCornerError(o.H[0], p.H_tile, L.size());
  o.off5 = ValidateTile(L, R, test::PerturbCorners(o.H[0], L.size(), 5.0, rng), refine, validate, &p.H_tile);
  o.off5_rejected = !o.off5.accepted;
  const TilePlan& other = s.plans[(which + s.plans.size() / 2) % s.plans.size()];
  o.mismatch = ValidateTile(L, s.ref(other.ref_rect), o.H[0], refine, validate, &p.H_tile);
  o.mismatch_rejected = !o.mismatch.accepted;
  return o;
}

struct Summary {
  int tiles = 0, kept_all = 0, kept_none = 0, off5_rejected = 0, mismatch_rejected = 0;
  double worst_spread = 0;      // over the tiles kept from every start
  double mean_from_truth = 0;   // start 0, over the tiles kept from every start
  double worst_from_truth = 0;  // the same, worst
};

Summary RunScene(const char* tag, const TileScene& s, const RefineOptions& refine, const ValidateOptions& validate) {
  Summary sum;
  for (size_t i = 0; i < s.plans.size(); ++i) {
    const TileOutcome o = Run(s, i, refine, validate, 100 + i);
    const int kept = static_cast<int>(std::count(o.kept.begin(), o.kept.end(), true));
    ++sum.tiles;
    sum.kept_none += kept == 0;
    sum.off5_rejected += o.off5_rejected;
    sum.mismatch_rejected += o.mismatch_rejected;
    if (kept == 3) {
      ++sum.kept_all;
      sum.worst_spread = std::max(sum.worst_spread, o.spread_px);
      sum.worst_from_truth = std::max(sum.worst_from_truth, o.from_truth_px);
      sum.mean_from_truth += o.from_truth_px;
    }
    std::cout << cv::format(
        "[%s %s] tile %2d: kept %d/3, spread %.2f px, from truth %.2f px; PSR %.1f NCC %.3f offset %.2f | 5 px off: "
        "%s (PSR %.1f, offset %.2f) | mismatched: %s (PSR %.1f NCC %.3f) %s\n",
        tag, RefineMethodName(refine.method).c_str(), s.plans[i].index, kept, o.spread_px, o.from_truth_px, o.valid.psr,
        o.valid.score, o.valid.offset_px, o.off5_rejected ? "rejected" : "KEPT", o.off5.psr, o.off5.offset_px,
        o.mismatch_rejected ? "rejected" : "KEPT", o.mismatch.psr, o.mismatch.score, o.mismatch.reason.c_str());
  }
  if (sum.kept_all) sum.mean_from_truth /= sum.kept_all;
  std::cout << cv::format(
      "[%s %s] %d tiles: kept from every start %d, from none %d; kept ones: worst spread %.2f px, %.2f px from the "
      "dataset's truth (mean; worst %.2f); 5 px off rejected %d, mismatched rejected %d\n",
      tag, RefineMethodName(refine.method).c_str(), sum.tiles, sum.kept_all, sum.kept_none, sum.worst_spread,
      sum.mean_from_truth, sum.worst_from_truth, sum.off5_rejected, sum.mismatch_rejected);
  return sum;
}

// What must hold of any scene: a tile is kept from every start or from none, and every tile moved
// 5 px off, or paired with the wrong reference tile, is rejected.
void ExpectStableAndStrict(const Summary& d) {
  EXPECT_EQ(d.kept_all + d.kept_none, d.tiles) << "a tile kept from some starts only";
  EXPECT_EQ(d.off5_rejected, d.tiles);
  EXPECT_EQ(d.mismatch_rejected, d.tiles);
}

// The scene at the default refinement and validation: stable and strict, at least `min_kept` tiles
// kept from every start, those within `max_spread` px of each other across starts.
Summary RunAtDefaults(const char* tag, const TileScene& s, int min_kept, double max_spread) {
  const Summary d = RunScene(tag, s, RefineOptions{}, ValidateOptions{});
  ExpectStableAndStrict(d);
  EXPECT_GE(d.kept_all, min_kept);
  EXPECT_LT(d.worst_spread, max_spread);
  return d;
}

// Measured (this mosaic, 3 starts per tile): the dense method keeps 5 of 20 tiles from every start
// and 15 from none, the kept ones within 0.82 px of each other; 20 of 20 tiles moved 5 px and 20 of
// 20 mismatched tiles are rejected. The patch method (at --min-score 0.3; at 0.6 it keeps nothing)
// kept 4 tiles from every start, 2 from some starts only, 15.7 px apart at worst, and kept one
// tile moved 5 px off.
TEST(AnnotateRealTiles, MapAndPhotoTilesAgreeFromEveryStart) {
  MAPGLUE_REQUIRE_SHARED(dir, "srif");
  const TileScene s = SrifMosaic(dir);
  ASSERT_EQ(s.plans.size(), 20u);
  RunAtDefaults("srif", s, 4, 1.0);
}

// The exact ground truth: tiles land within 1.5 px of it on average (measured 1.26, worst tile 1.81;
// the patch method: 1.46 mean, and it kept 4 of 9 tiles moved 5 px off).
TEST(AnnotateRealTiles, NirVisibleTilesLandOnTheExactTruth) {
  MAPGLUE_REQUIRE_SHARED(dir, "nir-vis-rs");
  const TileScene s = NirVisPair(dir);
  ASSERT_EQ(s.plans.size(), 9u);
  const Summary d = RunAtDefaults("nirvis", s, 7, 0.5);
  EXPECT_LT(d.mean_from_truth, 1.5);
  EXPECT_LT(d.worst_from_truth, 2.0);
}

}  // namespace
}  // namespace mapglue
