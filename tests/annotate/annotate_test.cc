// Tests of the annotation pipeline on a synthetic large pair: the generated map is the source,
// the generated aerial image warped by a known homography is the reference (a real cross-modal
// pair: roads are white in the map and dark in the photo).
#include "mapglue/annotate/annotate.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <opencv2/imgproc.hpp>
#include <random>
#include <string>
#include <vector>

#include "mapglue/core/error.h"
#include "mapglue/data/dataset.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/io/image.h"
#include "mapglue_build_info.h"
#include "test_util.h"

namespace mapglue {
namespace {

namespace fs = std::filesystem;

// Mild perspective + rotation (4 deg) + scale (1.04) + translation, about the image centre.
Homography TrueHomography(const cv::Size& size) {
  return Normalize(PerspectiveAboutCentre(size, 1.5e-5, -1.0e-5) * SimilarityAboutCentre(size, 4, 1.04, 23, -17));
}

struct Fixture {
  cv::Size size{2048, 2048};
  Homography H;  // ref from src
  cv::Mat src, ref;
  std::string dir, src_path, ref_path;
};

const Fixture& Pair() {
  static const Fixture f = [] {
    Fixture x;
    SceneOptions o;
    o.size = x.size;
    o.seed = 7;
    const SyntheticScene scene = GenerateScene(o);
    x.H = TrueHomography(x.size);
    x.src = scene.map;
    cv::warpPerspective(scene.aerial, x.ref, cv::Mat(x.H), x.size, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    x.dir = test::TempDir("annotate_pair");
    x.src_path = x.dir + "/src.tif";
    x.ref_path = x.dir + "/ref.tif";
    SaveImage(x.src_path, x.src);
    SaveImage(x.ref_path, x.ref);
    return x;
  }();
  return f;
}

// `n` points spread over the source (those mapping inside the reference), ref = H src + noise,
// and `outliers` of them displaced by 30..80 px.
std::vector<ControlPoint> NoisyPoints(const Fixture& f, int n, double sigma, int outliers, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(0, f.size.width - 1), uy(0, f.size.height - 1), far(30, 80);
  std::normal_distribution<double> noise(0, sigma);
  std::vector<ControlPoint> pts;
  while (static_cast<int>(pts.size()) < n) {
    ControlPoint p;
    p.src = {ux(rng), uy(rng)};
    p.ref = Project(f.H, p.src);
    if (p.ref.x < 0 || p.ref.y < 0 || p.ref.x > f.size.width - 1 || p.ref.y > f.size.height - 1) continue;
    p.ref += cv::Point2d(noise(rng), noise(rng));
    if (static_cast<int>(pts.size()) < outliers) p.ref += cv::Point2d(far(rng), -far(rng));
    pts.push_back(p);
  }
  return pts;
}

std::vector<TilePlan> InsidePlans(const Fixture& f) {
  std::vector<TilePlan> out;
  for (const auto& p : PlanTiles(f.size, f.size, f.H))
    if (p.inside && EmptyFraction(f.ref(p.ref_rect), 0) < 0.05) out.push_back(p);
  return out;
}

TEST(AnnotateControlPoints, ReadsCsvAndQgisPoints) {
  const std::string dir = test::TempDir("annotate_points");
  {
    std::ofstream csv(dir + "/p.csv");
    csv << "x_src,y_src,x_ref,y_ref\n# a comment\n10,20,30.5,40\n\n1;2;3;4;extra\n";
    std::ofstream qgis(dir + "/p.points");
    qgis << "#CRS: \nmapX,mapY,sourceX,sourceY,enable,dX,dY,residual\n"
         << "100.5,-200.5,10.5,-20.5,1,0,0,0\n7,7,7,7,0,0,0,0\n";
  }
  const auto csv = ReadControlPoints(dir + "/p.csv");
  ASSERT_EQ(csv.size(), 2u);
  EXPECT_EQ(csv[0].src, cv::Point2d(10, 20));
  EXPECT_EQ(csv[0].ref, cv::Point2d(30.5, 40));
  EXPECT_EQ(csv[0].line, 3);
  EXPECT_EQ(csv[1].ref, cv::Point2d(3, 4));
  const auto q = ReadControlPoints(dir + "/p.points");
  ASSERT_EQ(q.size(), 1u);  // the disabled row is skipped
  EXPECT_EQ(q[0].src, cv::Point2d(10, 20));
  EXPECT_EQ(q[0].ref, cv::Point2d(100, 200));
  // With a geotransform: origin (1000, 5000), 2 m pixels, north up.
  const auto g = ReadControlPoints(dir + "/p.points", {1000, 2, 0, 5000, 0, -2});
  EXPECT_NEAR(g[0].ref.x, (100.5 - 1000) / 2 - 0.5, 1e-9);
  EXPECT_NEAR(g[0].ref.y, (-200.5 - 5000) / -2 - 0.5, 1e-9);
  {
    std::ofstream bad(dir + "/bad.csv");
    bad << "1,2,3\n";
  }
  EXPECT_THROW(ReadControlPoints(dir + "/bad.csv"), Error);
}

TEST(AnnotateCoarse, RecoversHomographyFromNoisyPoints) {
  const Fixture& f = Pair();
  const auto pts = NoisyPoints(f, 200, 1.5, 6, 11);
  const CoarseResult r = EstimateCoarse(pts);
  const double err = MeanCornerError(r.H_ref_from_src, f.H, f.size);
  std::cout << "[coarse] 200 points, sigma 1.5 px, 6 outliers: corner error " << err << " px, RMS " << r.rms_px
            << " px, inliers " << r.num_inliers << "\n";
  EXPECT_LT(err, 1.0);
  EXPECT_LE(r.rms_px, 3.0);
  for (int i = 0; i < 6; ++i) EXPECT_FALSE(r.residuals[i].inlier) << i;
  EXPECT_EQ(r.num_inliers, 194);
  ASSERT_EQ(r.residuals.size(), 200u);

  const auto few = EstimateCoarse(NoisyPoints(f, 30, 1.0, 0, 12));
  ASSERT_FALSE(few.warnings.empty());
  EXPECT_NE(few.warnings[0].find("only 30 control points"), std::string::npos);
}

TEST(AnnotateCoarse, RefusesLargeNoiseNamingTheWorstPoints) {
  const Fixture& f = Pair();
  try {
    EstimateCoarse(NoisyPoints(f, 200, 10.0, 3, 13));
    FAIL() << "a coarse homography from 10 px noise was accepted";
  } catch (const Error& e) {
    const std::string msg = e.what();
    std::cout << "[coarse] sigma 10 px: " << msg.substr(0, 200) << "...\n";
    EXPECT_NE(msg.find("refused"), std::string::npos);
    EXPECT_NE(msg.find("worst points: #"), std::string::npos);
  }
  EXPECT_THROW(EstimateCoarse(NoisyPoints(f, 3, 1.0, 0, 14)), Error);
}

TEST(AnnotateTile, TileHomographiesMatchTheTruth) {
  const Fixture& f = Pair();
  const auto plans = PlanTiles(f.size, f.size, f.H);
  ASSERT_EQ(plans.size(), 16u);
  int inside = 0;
  for (const auto& p : plans) {
    EXPECT_EQ(p.src_rect.size(), cv::Size(512, 512));
    EXPECT_EQ(p.ref_rect.size(), cv::Size(512, 512));
    if (!p.inside) continue;
    ++inside;
    for (const cv::Point2d q :
         {cv::Point2d(0, 0), cv::Point2d(511, 0), cv::Point2d(255.5, 255.5), cv::Point2d(17, 400)}) {
      const cv::Point2d direct = Project(f.H, q + cv::Point2d(p.src_rect.tl())) - cv::Point2d(p.ref_rect.tl());
      EXPECT_LT(cv::norm(Project(p.H_tile, q) - direct), 1e-6);
    }
    // The reference tile is centred on the projected source centre.
    EXPECT_LT(cv::norm(Project(p.H_tile, {255.5, 255.5}) - cv::Point2d(255.5, 255.5)), 0.71);
  }
  EXPECT_GT(inside, 4);
  EXPECT_LT(inside, 16);  // the rotation pushes some corner tiles out of the reference
  TileOptions o;
  o.stride = 256;
  o.margin = 100;
  EXPECT_EQ(PlanTiles(f.size, f.size, f.H, o).size(), 36u);  // (2048 - 200 - 512) / 256 + 1 = 6 per side
  o.tile_size = 10;
  EXPECT_THROW(o.Check(), Error);
}

TEST(AnnotateRefine, BringsPerturbedTilesWithinOnePixel) {
  const Fixture& f = Pair();
  for (const RefineMethod method : {RefineMethod::kDense, RefineMethod::kPatches}) {
    RefineOptions options;
    options.method = method;
    const std::string name = RefineMethodName(method);
    std::mt19937_64 rng(5);
    std::uniform_real_distribution<double> amount(3.0, 5.0);
    double worst = 0, sum = 0;
    int n = 0;
    for (const auto& p : InsidePlans(f)) {
      const cv::Mat L = f.src(p.src_rect), R = f.ref(p.ref_rect);
      const Homography start = test::PerturbCorners(p.H_tile, L.size(), amount(rng), rng);
      const double before = MeanCornerError(start, p.H_tile, L.size());
      const RefineResult r = RefineTile(L, R, start, options);
      ASSERT_TRUE(r.success) << name << " tile " << p.index << ": " << r.failure;
      const double after = MeanCornerError(r.H, p.H_tile, L.size());
      std::cout << cv::format("[refine %s] tile %2d: corner error %.2f -> %.3f px (%d iterations)\n", name.c_str(),
                              p.index, before, after, r.iterations);
      EXPECT_LT(after, 1.0) << name << " tile " << p.index;
      worst = std::max(worst, after);
      sum += after;
      ++n;
    }
    ASSERT_GT(n, 4);
    std::cout << "[refine " << name << "] " << n << " tiles: mean " << sum / n << " px, worst " << worst << " px\n";
  }
}

TEST(AnnotateValidate, AcceptsTruePairsAndRejectsMismatchedOnes) {
  const Fixture& f = Pair();
  const auto plans = InsidePlans(f);
  for (const RefineMethod method : {RefineMethod::kDense, RefineMethod::kPatches}) {
    RefineOptions matching;
    matching.method = method;
    const std::string name = RefineMethodName(method);
    for (size_t i = 0; i < plans.size(); ++i) {
      const auto& p = plans[i];
      const cv::Mat L = f.src(p.src_rect);
      const ValidationResult good = ValidateTile(L, f.ref(p.ref_rect), p.H_tile, matching);
      // The wrong location: the reference tile of another cell, with this cell's homography.
      const auto& other = plans[(i + plans.size() / 2) % plans.size()];
      const ValidationResult bad = ValidateTile(L, f.ref(other.ref_rect), p.H_tile, matching);
      // The wrong location after refinement too (what the pipeline would do).
      const RefineResult moved = RefineTile(L, f.ref(other.ref_rect), p.H_tile, matching);
      const ValidationResult bad_refined = ValidateTile(L, f.ref(other.ref_rect), moved.H, matching, {}, &p.H_tile);
      std::cout << cv::format("[validate %s] tile %2d: true %s; mismatched %s; mismatched+refined %s\n", name.c_str(),
                              p.index, good.reason.c_str(), bad.accepted ? "accepted" : "rejected",
                              bad_refined.accepted ? "accepted" : "rejected");
      EXPECT_TRUE(good.accepted) << name << " " << p.index << ": " << good.reason;
      EXPECT_FALSE(bad.accepted) << name << " " << p.index << ": " << bad.reason;
      EXPECT_FALSE(bad_refined.accepted) << name << " " << p.index << ": " << bad_refined.reason;
    }
  }
}

TEST(AnnotateValidate, NfaOfTheBackgroundModel) {
  // 30 of 36 within 0.5 px of a 12 px search: very meaningful; uniform residuals: not.
  std::vector<double> good(30, 0.5), uniform;
  good.resize(36, std::numeric_limits<double>::infinity());
  EXPECT_LT(Log10Nfa(good, 12).log10_nfa, -40);
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(-12.5, 12.5);
  for (int i = 0; i < 36; ++i) uniform.push_back(std::hypot(u(rng), u(rng)));
  EXPECT_GT(Log10Nfa(uniform, 12).log10_nfa, 0);
  EXPECT_EQ(Log10Nfa({0.1, 0.1, 0.1}, 12).n, 3);
  EXPECT_TRUE(std::isinf(Log10Nfa({0.1, 0.1, 0.1}, 12).log10_nfa));
}

TEST(AnnotatePipeline, RunWritesMapDataThatReadsBackAndResumes) {
  const Fixture& f = Pair();
  const std::string out = test::TempDir("annotate_out");
  const CoarseResult coarse = EstimateCoarse(NoisyPoints(f, 200, 1.5, 4, 21));
  AnnotateOptions options;
  options.progress = false;
  options.scene = 3;
  const AnnotateSummary s = AnnotateScene(f.src_path, f.ref_path, coarse.H_ref_from_src, out, options);
  std::cout << "[pipeline] tiles " << s.tiles << ": kept " << s.kept << ", rejected " << s.rejected
            << ", skipped outside " << s.skipped_outside << ", empty " << s.skipped_empty << "\n";
  EXPECT_EQ(s.tiles, 16);
  EXPECT_EQ(s.kept + s.rejected + s.skipped_outside + s.skipped_empty, 16);
  EXPECT_GT(s.kept, 4);
  EXPECT_GT(s.skipped_outside + s.skipped_empty, 0);
  EXPECT_TRUE(fs::exists(out + "/report.json"));

  const Dataset ds = OpenDataset("mapdata:" + out);
  ASSERT_EQ(static_cast<int>(ds.pairs.size()), s.kept);
  for (const auto& pair : ds.pairs) {
    const int index = std::stoi(pair.name.substr(pair.name.find('/') + 1));
    const TileRecord& t = s.records[index];
    ASSERT_EQ(t.index, index);
    EXPECT_EQ(pair.name, "003/" + std::to_string(index));
    const Homography truth = TileHomography(f.H, t.src_rect.tl(), t.ref_rect.tl());
    const double coarse_err = MeanCornerError(t.H_coarse, truth, {512, 512});
    const double err = MeanCornerError(pair.H_1_from_0, truth, {512, 512});
    std::cout << cv::format("[pipeline] %s: coarse %.2f px -> refined %.3f px, PSR %.1f, optimum within %.2f px\n",
                            pair.name.c_str(), coarse_err, err, t.psr, t.offset_px);
    EXPECT_EQ(t.refine_method, "dense");
    EXPECT_GT(t.psr, 2.0);
    EXPECT_LT(err, 1.0) << pair.name;
    EXPECT_EQ(LoadImage(pair.path0).size(), cv::Size(512, 512));
  }

  // A second run redoes nothing; a lost record (an interrupted tile) is the only one redone.
  const AnnotateSummary again = AnnotateScene(f.src_path, f.ref_path, coarse.H_ref_from_src, out, options);
  EXPECT_EQ(again.processed, 0);
  EXPECT_EQ(again.resumed, 16);
  const std::string first_kept = ds.pairs.front().name;
  const int index = std::stoi(first_kept.substr(first_kept.find('/') + 1));
  fs::remove(out + "/003/.state/" + std::to_string(index) + ".json");
  const AnnotateSummary resumed = AnnotateScene(f.src_path, f.ref_path, coarse.H_ref_from_src, out, options);
  EXPECT_EQ(resumed.processed, 1);
  EXPECT_EQ(resumed.kept, s.kept);
  EXPECT_EQ(OpenDataset("mapdata:" + out).pairs.size(), ds.pairs.size());
  // Another coarse H into the same scene is refused.
  EXPECT_THROW(AnnotateScene(f.src_path, f.ref_path, Translation(5, 0) * coarse.H_ref_from_src, out, options), Error);
}

TEST(AnnotatePipeline, StagesRunSeparately) {
  const Fixture& f = Pair();
  const std::string out = test::TempDir("annotate_stages");
  AnnotateOptions options;
  options.progress = false;
  const AnnotateSummary tiled = AnnotateScene(f.src_path, f.ref_path, f.H, out, options, AnnotateStage::kTiled);
  ASSERT_GT(tiled.kept, 0);
  for (const auto& t : ReadTileRecords(out))
    if (t.status == "kept") {
      EXPECT_EQ(t.stage, AnnotateStage::kTiled);
    }
  const AnnotateSummary refined = ProcessTiles(out, -1, options, AnnotateStage::kRefined);
  EXPECT_EQ(refined.processed, tiled.kept);
  const AnnotateSummary validated = ProcessTiles(out, -1, options, AnnotateStage::kValidated);
  EXPECT_EQ(validated.processed, tiled.kept);
  EXPECT_EQ(validated.kept + validated.rejected, tiled.kept);
  EXPECT_EQ(ProcessTiles(out, -1, options, AnnotateStage::kValidated).processed, 0);
  EXPECT_EQ(static_cast<int>(OpenDataset("mapdata:" + out).pairs.size()), validated.kept);
}

}  // namespace
}  // namespace mapglue

namespace mapglue {
namespace {

TEST(AnnotateCli, CoarseThenRunAndRefusal) {
  const Fixture& f = Pair();
  const std::string dir = test::TempDir("annotate_cli");
  auto write_points = [&](const std::string& path, double sigma) {
    std::ofstream csv(path);
    csv << "x_src,y_src,x_ref,y_ref\n" << std::setprecision(10);
    for (const auto& p : NoisyPoints(f, 200, sigma, 3, 31))
      csv << p.src.x << "," << p.src.y << "," << p.ref.x << "," << p.ref.y << "\n";
  };
  write_points(dir + "/good.csv", 1.0);
  write_points(dir + "/bad.csv", 10.0);
  const std::string cli = MAPGLUE_CLI;
  std::string output;
  ASSERT_EQ(test::RunCommand(cli + " annotate coarse --points " + dir + "/good.csv --src " + f.src_path + " --out " +
                                 dir + "/H.json",
                             &output),
            0)
      << output;
  EXPECT_LT(MeanCornerError(ReadCoarseHomography(dir + "/H.json"), f.H, f.size), 1.0);
  EXPECT_EQ(test::RunCommand(cli + " annotate coarse --points " + dir + "/bad.csv --out " + dir + "/bad.json", &output),
            1);
  EXPECT_NE(output.find("refused"), std::string::npos) << output;
  ASSERT_EQ(test::RunCommand(cli + " annotate run --quiet --src " + f.src_path + " --ref " + f.ref_path + " --points " +
                                 dir + "/good.csv --out " + dir + "/out --scene 1",
                             &output),
            0)
      << output;
  EXPECT_NE(output.find("kept"), std::string::npos) << output;
  EXPECT_TRUE(fs::exists(dir + "/out/001/coarse.json"));
  EXPECT_GT(OpenDataset("mapdata:" + dir + "/out").pairs.size(), 0u);
  ASSERT_EQ(test::RunCommand(cli + " annotate validate --quiet --dir " + dir + "/out", &output), 0) << output;
  EXPECT_NE(output.find("0 processed"), std::string::npos) << output;
  EXPECT_NE(test::RunCommand(cli + " annotate validate --quiet --refine-method bogus --dir " + dir + "/out", &output),
            0);
  EXPECT_NE(output.find("refine-method"), std::string::npos) << output;
}

}  // namespace
}  // namespace mapglue
