#include "mapglue/eval/benchmark.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/io/image.h"
#include "test_util.h"

namespace mapglue {
namespace {

namespace fs = std::filesystem;

// A dataset of synthetic aerial pairs: image1 is image0 warped by a known homography and given a
// photometric change. Images are 800x600, so the protocol's resize to 640 px is exercised too.
Dataset SyntheticDataset(const std::string& dir, int pairs, bool wrong_truth = false) {
  Dataset d;
  d.kind = "test";
  d.root = dir;
  for (int i = 0; i < pairs; ++i) {
    SceneOptions o;
    o.size = {800, 600};
    o.seed = 100 + i;
    const cv::Mat aerial = GenerateScene(o).aerial;
    const Homography h = Homography{1.02, 0.03, 12, -0.02, 0.99, -8, 1e-5, 0, 1};
    cv::Mat other;
    cv::warpPerspective(aerial, other, cv::Mat(h), aerial.size());
    other.convertTo(other, -1, 0.8, 30);
    ImagePair p;
    p.name = "synthetic/" + std::to_string(i);
    p.path0 = (fs::path(dir) / (std::to_string(i) + "_0.png")).string();
    p.path1 = (fs::path(dir) / (std::to_string(i) + "_1.png")).string();
    SaveImage(p.path0, aerial);
    SaveImage(p.path1, other);
    p.H_1_from_0 = wrong_truth ? Translation(15, 0) * h : h;
    d.pairs.push_back(p);
  }
  return d;
}

EvalOptions Quick() {
  EvalOptions o;
  o.difficulties = {Difficulty::kEasy, Difficulty::kHard};
  o.repeats = 2;
  o.progress = false;
  return o;
}

TEST(Benchmark, SiftRecoversKnownTransformsOnSyntheticPairs) {
  const Dataset d = SyntheticDataset(test::TempDir("bench-synth"), 2);
  auto sift = MakeMethod("sift");
  const EvalReport r = RunBenchmark(d, "test:synthetic", *sift, Quick());
  ASSERT_EQ(r.cells.size(), 2u * 2 * 2);
  ASSERT_EQ(r.summary.size(), 2u);
  for (const auto& s : r.summary) {
    EXPECT_EQ(s.cells, 4);
    EXPECT_GT(s.auc[2], 70.0) << DifficultyName(s.difficulty);  // AUC@10
    EXPECT_GT(s.correct[0], 50.0);
    EXPECT_GE(s.matches, s.inliers);
    EXPECT_GT(s.seconds, 0.0);
  }
  for (const auto& c : r.cells) EXPECT_LT(c.error, 3.0) << c.pair << " " << DifficultyName(c.difficulty);

  // Same seed, same numbers; another seed draws other transforms.
  const EvalReport again = RunBenchmark(d, "test:synthetic", *sift, Quick());
  for (size_t i = 0; i < r.cells.size(); ++i) {
    EXPECT_EQ(r.cells[i].error, again.cells[i].error);
    EXPECT_EQ(r.cells[i].matches, again.cells[i].matches);
  }
  EvalOptions other = Quick();
  other.seed = 9;
  EXPECT_NE(RunBenchmark(d, "test:synthetic", *sift, other).cells[0].rotation_deg, r.cells[0].rotation_deg);

  const nlohmann::json j = ReportToJson(r);
  EXPECT_EQ(j["pairs"].size(), r.cells.size());
  EXPECT_NEAR(j["summary"]["easy"]["auc@10"].get<double>(), r.summary[0].auc[2], 1e-9);
  EXPECT_TRUE(j["summary"]["hard"].contains("correct@5"));
  EXPECT_EQ(j["options"]["ransac"]["max_iterations"], 10000);
  EXPECT_NE(FormatTables({r}).find("easy@3"), std::string::npos);
  // Throughput: every cell over the run's wall time, which covers each cell's own seconds.
  for (const auto& c : r.cells) EXPECT_GE(r.wall_seconds, c.seconds);
  EXPECT_NEAR(j["cells_per_minute"].get<double>(), 60.0 * r.cells.size() / r.wall_seconds, 1e-9);
  EXPECT_NE(FormatTables({r}).find("cells per minute"), std::string::npos);
}

// The saved matches re-estimate to the error the benchmark scored (same RANSAC seed), and a broken
// cell file is refused naming the file.
TEST(Benchmark, SavedMatchesReproduceTheCellsError) {
  const std::string dir = test::TempDir("bench-saved");
  const Dataset d = SyntheticDataset(dir + "/images", 1);
  auto sift = MakeMethod("sift");
  EvalOptions o = Quick();
  o.repeats = 1;
  o.matches_dir = dir + "/matches";
  const EvalReport r = RunBenchmark(d, "test:synthetic", *sift, o);
  ASSERT_EQ(r.cells.size(), 2u);
  for (const CellRecord& cell : r.cells) {
    const std::string file = o.matches_dir + "/synthetic_0_" + DifficultyName(cell.difficulty) + "_0.json";
    const CellMatches c = ReadCellMatches(file);
    EXPECT_EQ(c.pair, cell.pair);
    EXPECT_EQ(c.difficulty, cell.difficulty);
    EXPECT_EQ(static_cast<int>(c.points0.size()), cell.matches);
    EXPECT_EQ(static_cast<int>(std::count(c.inliers.begin(), c.inliers.end(), true)), cell.inliers);
    ASSERT_TRUE(c.success);
    EXPECT_NEAR(MeanCornerError(c.estimate, c.truth, c.size), cell.error, 1e-3);
    RansacOptions ransac = o.ransac;
    ransac.seed = static_cast<int>(cell.seed & 0x7fffffff);
    const HomographyResult again = EstimateHomography(c.points0, c.points1, ransac, c.scores);
    EXPECT_EQ(again.num_inliers, cell.inliers);
    EXPECT_NEAR(MeanCornerError(again.H, c.truth, c.size), cell.error, 1e-3);
  }
  // A cell the verification refuses is saved as refused, with the reason (its H kept to inspect).
  EvalOptions strict = o;
  strict.verify = true;
  strict.verify_options.min_inliers = 1000000;
  strict.matches_dir = dir + "/refused";
  const EvalReport refused = RunBenchmark(d, "test:synthetic", *sift, strict);
  for (const CellRecord& cell : refused.cells) {
    ASSERT_FALSE(cell.success);
    const nlohmann::json j =
        test::ReadJson(strict.matches_dir + "/synthetic_0_" + DifficultyName(cell.difficulty) + "_0.json");
    EXPECT_FALSE(j["success"].get<bool>());
    EXPECT_NE(j["failure"].get<std::string>().find("not verified"), std::string::npos) << j["failure"];
  }
  const std::string broken = dir + "/broken.json";
  WriteTextAtomically(broken, "{\"pair\": \"x\"}");
  try {
    ReadCellMatches(broken);
    FAIL() << "a broken cell file was read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("broken.json"), std::string::npos) << e.what();
  }
}

TEST(Benchmark, SavedCellsOfAnEnsembleNameEveryMembersRegistration) {
  // Two members: the saved cell names the winner and gives each member's H, the winner's being
  // the cell's estimate; one method saves no ensemble.
  const std::string dir = test::TempDir("bench-saved-ensemble");
  const Dataset d = SyntheticDataset(dir + "/images", 1);
  auto sift = MakeMethod("sift"), orb = MakeMethod("orb");
  EvalOptions o = Quick();
  o.repeats = 1;
  o.difficulties = {Difficulty::kEasy};
  o.matches_dir = dir + "/matches";
  const EvalReport r = RunBenchmark(d, "test:synthetic", {sift.get(), orb.get()}, o);
  ASSERT_EQ(r.cells.size(), 1u);
  const nlohmann::json j = test::ReadJson(o.matches_dir + "/synthetic_0_easy_0.json");
  ASSERT_TRUE(j.contains("ensemble") && j["ensemble"].is_object()) << j.dump().substr(0, 300);
  const nlohmann::json& e = j["ensemble"];
  ASSERT_EQ(e["candidates"].size(), 2u);
  EXPECT_EQ(e["winner"], r.cells[0].winner);
  bool winner_seen = false;
  for (const auto& c : e["candidates"]) {
    if (c["success"].get<bool>()) {
      EXPECT_TRUE(c["estimate"].is_array());
    }
    if (c["method"] == e["winner"]) {
      winner_seen = true;
      EXPECT_EQ(c["estimate"], j["estimate"]);
    }
  }
  EXPECT_TRUE(winner_seen);
  o.matches_dir = dir + "/single";
  RunBenchmark(d, "test:synthetic", *sift, o);
  EXPECT_TRUE(test::ReadJson(o.matches_dir + "/synthetic_0_easy_0.json")["ensemble"].is_null());
}

TEST(Benchmark, WrongGroundTruthScoresZero) {
  // The same pairs with the truth shifted by 15 px: every estimate is ~15 px off.
  const Dataset d = SyntheticDataset(test::TempDir("bench-wrong"), 1, /*wrong_truth=*/true);
  auto sift = MakeMethod("sift");
  const EvalReport r = RunBenchmark(d, "test:wrong", *sift, Quick());
  for (const auto& s : r.summary) {
    EXPECT_LT(s.auc[2], 1.0);
    EXPECT_LT(s.correct[2], 5.0);
  }
}

// Real pairs with thresholds: NIR against visible aerial images is within SIFT's reach (measured on
// pairs 1-8, easy: AUC@3/5/10 = 88/93/96 %, hard: 70/82/91 %), so the whole protocol (reader
// convention, resize, warp, estimate, score) must reproduce that order of accuracy.
TEST(Benchmark, SiftOnRealNirVisiblePairs) {
  MAPGLUE_REQUIRE_SHARED(dir, "nir-vis-rs/Aerial");
  const Dataset d = SelectPairs(OpenDataset("nirvis:" + dir), "1-4");
  auto sift = MakeMethod("sift");
  EvalOptions o = Quick();
  o.repeats = 1;
  const EvalReport r = RunBenchmark(d, "nirvis:Aerial", *sift, o);
  EXPECT_GT(r.summary[0].auc[1], 70.0) << FormatTables({r});  // easy AUC@5
  EXPECT_GT(r.summary[1].auc[2], 60.0) << FormatTables({r});  // hard AUC@10
  EXPECT_GT(r.summary[0].correct[0], 30.0);
}

TEST(Benchmark, RejectsMissingImagesAndBadOptions) {
  Dataset d;
  d.pairs.push_back({"x", "no-such-a.png", "no-such-b.png"});
  auto sift = MakeMethod("sift");
  EXPECT_THROW(RunBenchmark(d, "csv:list.csv", *sift, Quick()), Error);
  EvalOptions o = Quick();
  o.repeats = 0;
  EXPECT_THROW(o.Check(), Error);
}

}  // namespace
}  // namespace mapglue
