// `mapglue register` end to end: outputs, batches, exit codes and messages.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <sstream>

#include "mapglue/annotate/coarse.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/io/image.h"
#include "mapglue/io/raster.h"
#include "mapglue_build_info.h"
#include "test_util.h"

namespace mapglue {
namespace {

using test::ReadJson;

namespace fs = std::filesystem;

// Without rotation search and with fewer keypoints (the rotations here are within 30 degrees).
std::string Cli(const std::string& args) {
  return std::string(MAPGLUE_CLI) + " " + args + " --rotations 1 --max-keypoints 1024";
}

// REF: a generated aerial scene as a UTM GeoTIFF (and as a plain PNG); SRC_k: its map rotated by
// 10 k degrees and shifted.
struct Scene {
  std::string ref_tif, ref_png;
  std::vector<std::string> sources;
  std::vector<Homography> ref_from_src;
  cv::Size src_size{440, 400};
};

Scene MakeScene(const std::string& dir, int count) {
  SceneOptions o;
  o.size = {512, 480};
  o.seed = 12;
  const SyntheticScene s = GenerateScene(o);
  Scene scene;
  scene.ref_tif = dir + "/ref.tif";
  scene.ref_png = dir + "/ref.png";
  test::WriteGeoTiff(scene.ref_tif, s.aerial, {300000.0, 0.5, 0.0, 4500000.0, 0.0, -0.5}, 32650);
  SaveImage(scene.ref_png, s.aerial);
  for (int k = 0; k < count; ++k) {
    cv::Mat r = cv::getRotationMatrix2D(cv::Point2f(256, 240), 10.0 * (k + 1), 1.0);
    r.at<double>(0, 2) -= 36;
    r.at<double>(1, 2) -= 40;
    const Homography t(r.at<double>(0, 0), r.at<double>(0, 1), r.at<double>(0, 2), r.at<double>(1, 0),
                       r.at<double>(1, 1), r.at<double>(1, 2), 0, 0, 1);
    cv::Mat warped;
    cv::warpPerspective(s.map, warped, cv::Mat(t), scene.src_size, cv::INTER_AREA, cv::BORDER_CONSTANT,
                        cv::Scalar(240, 240, 240));
    scene.sources.push_back(dir + "/map" + std::to_string(k) + ".png");
    SaveImage(scene.sources.back(), warped);
    scene.ref_from_src.push_back(Invert(t));
  }
  return scene;
}

TEST(CliRegister, WritesEveryOutputAndTheCornersLandOnTheTruth) {
  const std::string dir = test::TempDir("cli-register-one");
  const Scene scene = MakeScene(dir, 1);
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli("register " + scene.sources[0] + " --ref " + scene.ref_tif + " --out " + dir +
                                 "/out --transform affine"),
                             &out),
            0)
      << out;
  for (const char* f : {"georef.tif", "gcps.vrt", "gcps.points", "overlay.png", "matches.png", "report.json"})
    EXPECT_TRUE(fs::exists(fs::path(dir) / "out" / f)) << f << "\n" << out;
  for (const auto& e : fs::directory_iterator(dir + "/out"))
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << "temporary file left behind";
  const nlohmann::json r = ReadJson(dir + "/out/report.json");
  ASSERT_TRUE(r["success"].get<bool>()) << r.dump(1);
  EXPECT_TRUE(r["georeferenced"].get<bool>());
  EXPECT_GT(r["num_inliers"].get<int>(), 4);
  ASSERT_EQ(r["model"]["src_corners"].size(), 4u);
  const Georeference ref = ReadGeoreference(scene.ref_tif);
  for (const auto& c : r["model"]["src_corners"]) {
    const cv::Point2d src(c["src"][0].get<double>(), c["src"][1].get<double>());
    const cv::Point2d map(c["map"][0].get<double>(), c["map"][1].get<double>());
    const cv::Point2d truth = ref.ToMap(Project(scene.ref_from_src[0], src));
    EXPECT_LT(cv::norm(map - truth), 0.5 * 1.5) << "corner " << src << ": map " << map << " truth " << truth;
  }
  for (const auto& p : r["control_points"]) {
    EXPECT_TRUE(p.contains("residual_px") && p.contains("residual_map") && p.contains("map"));
    if (p["inlier"].get<bool>()) {
      EXPECT_NEAR(p["residual_map"].get<double>(), 0.5 * p["residual_px"].get<double>(), 1e-6);
    }
  }
  // gcps.points reads back (annotate's reader) to the points of the report.
  const auto back = ReadControlPoints(dir + "/out/gcps.points", ref.geotransform);
  int inliers = 0;
  for (const auto& p : r["control_points"]) inliers += p["inlier"].get<bool>();
  EXPECT_EQ(static_cast<int>(back.size()), inliers);
  const CoarseResult refit = EstimateCoarse(back, {});
  for (const auto& c : r["model"]["src_corners"]) {
    const cv::Point2d src(c["src"][0].get<double>(), c["src"][1].get<double>());
    const cv::Point2d ref_px(c["ref"][0].get<double>(), c["ref"][1].get<double>());
    EXPECT_LT(cv::norm(Project(refit.H_ref_from_src, src) - ref_px), 0.05);
  }
}

TEST(CliRegister, ABatchWithANoiseSourceReportsItsFailureAndARerunRedoesOnlyIt) {
  const std::string dir = test::TempDir("cli-register-batch");
  Scene scene = MakeScene(dir, 2);
  cv::Mat noise(400, 400, CV_8UC3);
  cv::randu(noise, cv::Scalar::all(0), cv::Scalar::all(255));
  const std::string noise_path = dir + "/noise.png";
  SaveImage(noise_path, noise);
  {
    std::ofstream list(dir + "/list.txt");
    list << "# sources\n" << scene.sources[0] << "\n" << noise_path << "\n\n" << scene.sources[1] << "\n";
  }
  const std::string out_dir = dir + "/out";
  std::string out;
  EXPECT_EQ(test::RunCommand(Cli("register --list " + dir + "/list.txt --ref " + scene.ref_tif + " --out " + out_dir),
                             &out),
            1)
      << out;
  for (const std::string stem : {"map0", "map1"}) {
    const nlohmann::json r = ReadJson(fs::path(out_dir) / stem / "report.json");
    EXPECT_TRUE(r["success"].get<bool>()) << stem << "\n" << out;
    EXPECT_TRUE(fs::exists(fs::path(out_dir) / stem / "georef.tif")) << stem;
  }
  const nlohmann::json bad = ReadJson(fs::path(out_dir) / "noise" / "report.json");
  EXPECT_FALSE(bad["success"].get<bool>());
  EXPECT_FALSE(bad.value("failure", "").empty());
  EXPECT_FALSE(fs::exists(fs::path(out_dir) / "noise" / "georef.tif"));
  std::ifstream csv(out_dir + "/summary.csv");
  std::string line;
  int rows = 0, ok = 0;
  std::getline(csv, line);
  EXPECT_EQ(line.rfind("src,out,success", 0), 0u) << line;
  while (std::getline(csv, line)) {
    ++rows;
    ok += line.find(",1,") != std::string::npos;
  }
  EXPECT_EQ(rows, 3);
  EXPECT_EQ(ok, 2);
  // The rerun skips the two successes and redoes the failed one.
  const auto before = fs::last_write_time(fs::path(out_dir) / "map0" / "report.json");
  EXPECT_EQ(test::RunCommand(Cli("register --list " + dir + "/list.txt --ref " + scene.ref_tif + " --out " + out_dir),
                             &out),
            1)
      << out;
  EXPECT_NE(out.find("2 done before"), std::string::npos) << out;
  EXPECT_NE(out.find("noise.png"), std::string::npos) << out;
  EXPECT_EQ(fs::last_write_time(fs::path(out_dir) / "map0" / "report.json"), before);
  EXPECT_TRUE(fs::exists(fs::path(out_dir) / "noise" / "report.json"));
}

TEST(CliRegister, ReferenceWithoutGeoreferencingGivesPixelOutputsAndAClearErrorForGeorefOnes) {
  const std::string dir = test::TempDir("cli-register-pixels");
  const Scene scene = MakeScene(dir, 1);
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli("register " + scene.sources[0] + " --ref " + scene.ref_png + " --out " + dir + "/out"),
                             &out),
            0)
      << out;
  EXPECT_NE(out.find("no georeferencing"), std::string::npos) << out;
  EXPECT_NE(out.find("REF pixels"), std::string::npos) << out;
  const nlohmann::json r = ReadJson(dir + "/out/report.json");
  EXPECT_TRUE(r["success"].get<bool>());
  EXPECT_FALSE(r["georeferenced"].get<bool>());
  EXPECT_TRUE(fs::exists(dir + "/out/gcps.points"));
  EXPECT_FALSE(fs::exists(dir + "/out/georef.tif"));
  EXPECT_FALSE(fs::exists(dir + "/out/gcps.vrt"));
  // gcps.points in REF's QGIS pixel coordinates reads back without a geotransform.
  const auto back = ReadControlPoints(dir + "/out/gcps.points");
  ASSERT_FALSE(back.empty());
  EXPECT_LT(cv::norm(back[0].ref - Project(scene.ref_from_src[0], back[0].src)), 2.0);
  // Asking for a georeferenced output is a clear error, before any work.
  EXPECT_EQ(test::RunCommand(Cli("register " + scene.sources[0] + " --ref " + scene.ref_png + " --out " + dir +
                                 "/out2 --outputs gcps.points,georef.tif,report.json"),
                             &out),
            1)
      << out;
  EXPECT_NE(out.find("georef.tif needs a georeferenced REF"), std::string::npos) << out;
  EXPECT_NE(out.find(scene.ref_png), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(dir + "/out2/report.json"));
}

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

TEST(CliRegister, ASecondRunWithTheCacheReadsReferenceFeaturesAndGivesTheSameResult) {
  const std::string dir = test::TempDir("cli-register-cache");
  const Scene scene = MakeScene(dir, 1);
  const std::string cache = dir + "/cache";
  auto run = [&](const std::string& out_dir, std::string* out) {
    return test::RunCommand(Cli("register " + scene.sources[0] + " --ref " + scene.ref_tif + " --out " + out_dir +
                                " --cache " + cache + " --outputs gcps.points"),
                            out);
  };
  std::string out1, out2;
  ASSERT_EQ(run(dir + "/out1", &out1), 0) << out1;
  const nlohmann::json r1 = ReadJson(dir + "/out1/report.json");
  ASSERT_TRUE(r1["success"].get<bool>()) << r1.dump(1);
  const int extracted = r1["ref_features"]["extracted"].get<int>();
  EXPECT_GE(extracted, 1);
  EXPECT_EQ(r1["ref_features"]["read_from_cache"].get<int>(), 0);
  EXPECT_EQ(r1["options"]["cache_dir"].get<std::string>(), cache);
  int files = 0;
  for (const auto& e : fs::directory_iterator(cache)) {
    EXPECT_EQ(e.path().extension(), ".features") << e.path();
    ++files;
  }
  EXPECT_EQ(files, extracted) << "one cache file per feature set extracted";
  EXPECT_NE(out1.find(std::to_string(extracted) + " extracted"), std::string::npos) << out1;

  // Another output folder (the same one would be skipped as done): nothing extracted, every set
  // read from the folder, and the same control points and model.
  ASSERT_EQ(run(dir + "/out2", &out2), 0) << out2;
  const nlohmann::json r2 = ReadJson(dir + "/out2/report.json");
  ASSERT_TRUE(r2["success"].get<bool>()) << r2.dump(1);
  EXPECT_EQ(r2["ref_features"]["extracted"].get<int>(), 0);
  EXPECT_EQ(r2["ref_features"]["read_from_cache"].get<int>(), extracted);
  EXPECT_EQ(r2["ref_features"]["cache_entries_rejected"].get<int>(), 0);
  EXPECT_NE(out2.find("0 extracted"), std::string::npos) << out2;
  EXPECT_NE(out2.find(std::to_string(extracted) + " read from " + cache), std::string::npos) << out2;
  EXPECT_EQ(r2["model"], r1["model"]);
  EXPECT_EQ(r2["control_points"], r1["control_points"]);
  EXPECT_EQ(ReadFile(dir + "/out2/gcps.points"), ReadFile(dir + "/out1/gcps.points"));

  // A file where the cache folder should be: a clear error naming it, before any work.
  const std::string file = dir + "/not-a-folder";
  std::ofstream(file) << "x\n";
  std::string out3;
  EXPECT_EQ(test::RunCommand(Cli("register " + scene.sources[0] + " --ref " + scene.ref_tif + " --out " + dir +
                                 "/out3 --cache " + file),
                             &out3),
            1)
      << out3;
  EXPECT_NE(out3.find(file + ": cannot create the feature cache folder"), std::string::npos) << out3;
}

TEST(CliRegister, ScalesAreParsedAndBadOnesAreClearErrors) {
  const std::string dir = test::TempDir("cli-register-scales");
  const Scene scene = MakeScene(dir, 1);
  // Bad lists: exit 1 with a message naming the value, before any source is read or written.
  struct Case {
    std::string scales, needle;
  };
  const std::vector<Case> bad = {
      {"1,abc", "--scales: 'abc' is not a number"},      {"2,,0.5", "--scales: '' is not a number"},
      {"0", "a scale must be in [1/64, 64], got 0"},     {"-2", "a scale must be in [1/64, 64], got -2"},
      {"100", "a scale must be in [1/64, 64], got 100"}, {"nan", "a scale must be in [1/64, 64]"},
  };
  for (const auto& c : bad) {
    std::string out;
    const std::string out_dir = dir + "/bad";
    EXPECT_EQ(test::RunCommand(Cli("register " + scene.sources[0] + " --ref " + scene.ref_tif + " --out " + out_dir +
                                   " --scales '" + c.scales + "'"),
                               &out),
              1)
        << c.scales << "\n"
        << out;
    EXPECT_NE(out.find(c.needle), std::string::npos) << c.scales << "\n" << out;
    EXPECT_FALSE(fs::exists(out_dir + "/report.json")) << c.scales;
  }
  // A source the first coarse match cannot verify (noise): the scale search matches exactly the
  // scales given (spaces allowed), in order, each in one REF window; `none` searches none.
  cv::Mat noise(400, 400, CV_8UC3);
  cv::randu(noise, cv::Scalar::all(0), cv::Scalar::all(255));
  const std::string noise_path = dir + "/noise.png";
  SaveImage(noise_path, noise);
  struct Good {
    std::string scales;
    std::vector<double> expected;
  };
  for (const Good& g : {Good{" 2, 0.5 ", {2, 0.5}}, Good{"none", {}}}) {
    std::string out;
    const std::string out_dir = dir + "/noise-" + std::to_string(g.expected.size());
    EXPECT_EQ(test::RunCommand(Cli("register " + noise_path + " --ref " + scene.ref_tif + " --out " + out_dir +
                                   " --fine off --coarse-windows 1 --scales '" + g.scales + "'"),
                               &out),
              1)
        << g.scales << "\n"
        << out;
    const nlohmann::json r = ReadJson(out_dir + "/report.json");
    EXPECT_FALSE(r["success"].get<bool>());
    EXPECT_EQ(r["options"]["scales"].get<std::vector<double>>(), g.expected) << g.scales;
    std::vector<double> tried;
    ASSERT_FALSE(r["coarse_attempts"].empty());
    EXPECT_EQ(r["coarse_attempts"][0]["kind"], "whole");
    for (const auto& a : r["coarse_attempts"]) {
      if (a["kind"] != "scale") continue;
      tried.push_back(a["scale"].get<double>());
      EXPECT_EQ(a["windows"].get<int>(), 1) << "matched, in one REF window: " << a.dump();
    }
    EXPECT_EQ(tried, g.expected) << g.scales << "\n" << r["coarse_attempts"].dump(1);
  }
}

TEST(CliRegister, BadInputsExitOneNamingTheFile) {
  const std::string dir = test::TempDir("cli-register-bad");
  const Scene scene = MakeScene(dir, 1);
  const std::string text = dir + "/notes.txt";
  std::ofstream(text) << "not an image\n";
  struct Case {
    std::string args, needle;
  };
  const std::vector<Case> cases = {
      {dir + "/missing.png --ref " + scene.ref_tif, dir + "/missing.png"},
      {text + " --ref " + scene.ref_tif, text},
      {scene.sources[0] + " --ref " + dir + "/nothing.tif", dir + "/nothing.tif"},
      {scene.sources[0] + " --ref " + text, text},
      {scene.sources[0] + " --ref " + scene.ref_tif + " --transform spline", "--transform"},
      {"--ref " + scene.ref_tif, "no SRC"},
  };
  for (const auto& c : cases) {
    std::string out;
    EXPECT_EQ(test::RunCommand(Cli("register " + c.args + " --out " + dir + "/out"), &out), 1) << c.args << "\n" << out;
    EXPECT_NE(out.find(c.needle), std::string::npos) << c.args << "\n" << out;
  }
  // A failed source still gets its report.json, with the reason.
  const nlohmann::json r = ReadJson(dir + "/out/report.json");
  EXPECT_FALSE(r["success"].get<bool>());
}

}  // namespace
}  // namespace mapglue
