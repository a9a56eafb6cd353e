// The mapglue program end to end: exit codes, messages, outputs.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <functional>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "mapglue/core/files.h"
#include "mapglue/core/safetensors.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/io/image.h"
#include "mapglue/pipeline/model.h"
#include "mapglue_build_info.h"
#include "test_util.h"

namespace mapglue {
namespace {

using test::ReadJson;

namespace fs = std::filesystem;

std::string Cli(const std::string& args) { return std::string(MAPGLUE_CLI) + " " + args; }

// dir/a.png, a 320 x 240 synthetic aerial image, and dir/b.png, it shifted by (dx, dy) px.
void WriteShiftedPair(const std::string& dir, double dx, double dy) {
  SceneOptions scene;
  scene.size = {320, 240};
  const SyntheticScene s = GenerateScene(scene);
  cv::Mat shifted;
  cv::warpAffine(s.aerial, shifted, cv::Mat(cv::Matx23d(1, 0, dx, 0, 1, dy)), s.aerial.size());
  SaveImage(dir + "/a.png", s.aerial);
  SaveImage(dir + "/b.png", shifted);
}

TEST(Cli, InfoPrintsVersionsThreadsAndDevices) {
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli("info"), &out), 0) << out;
  for (const char* key : {"libtorch", "opencv", "gdal", "torch threads", "BLAS", "devices"})
    EXPECT_NE(out.find(key), std::string::npos) << key << " missing in:\n" << out;
}

TEST(Cli, ModelPrintsAndSetsAModelFilesConfigurationKeepingItsTensors) {
  const std::string dir = test::TempDir("cli-model");
  const std::string path = dir + "/m.safetensors", out = dir + "/set.safetensors";
  WriteInitialModel(path, ModelConfig::Named("fastmapglue"), 3);
  std::string text;
  ASSERT_EQ(test::RunCommand(Cli("model " + path), &text), 0) << text;
  EXPECT_NE(text.find("\"fine_temperature\": 0.1"), std::string::npos) << text;
  ASSERT_EQ(test::RunCommand(Cli("model " + path + " --set fine_temperature=0.03 --set matcher.filter_threshold=0.2 --out " + out), &text), 0)
      << text;
  const SafeTensors before = ReadSafetensors(path), after = ReadSafetensors(out);
  const ModelConfig set = ReadModelConfig(after);
  EXPECT_EQ(set.fine_temperature, 0.03);
  EXPECT_EQ(set.matcher.filter_threshold, 0.2);
  EXPECT_EQ(ReadModelConfig(before).fine_temperature, 0.1);  // FILE itself untouched with --out
  ASSERT_EQ(before.tensors.size(), after.tensors.size());
  for (const auto& [name, t] : before.tensors) EXPECT_EQ(t.bytes, after.at(name).bytes) << name;
  // Refused, and OUT left as it was: an unknown key, a value that is not JSON, a bad value, and
  // a key that changes the architecture (the tensors no longer fit).
  for (const char* bad : {"nope=1", "fine_temperature=abc", "fine_temperature=-1", "matcher.n_layers=5"}) {
    EXPECT_EQ(test::RunCommand(Cli("model " + path + " --set " + bad + " --out " + out), &text), 1) << bad;
    EXPECT_NE(text.find("mapglue: error:"), std::string::npos) << bad << ": " << text;
    EXPECT_EQ(ReadModelConfig(ReadSafetensors(out)).fine_temperature, 0.03) << bad;
    EXPECT_FALSE(fs::exists(out + ".staged")) << bad;
  }
}

TEST(Cli, ModelAveragesTheWeightsOfModelFiles) {
  const std::string dir = test::TempDir("cli-model-average");
  const std::string a = dir + "/a.safetensors", b = dir + "/b.safetensors", out = dir + "/mean.safetensors";
  WriteInitialModel(a, ModelConfig::Named("fastmapglue"), 3);
  WriteInitialModel(b, ModelConfig::Named("fastmapglue"), 4);
  std::string text;
  ASSERT_EQ(test::RunCommand(Cli("model " + a + " --average " + b + " --out " + out), &text), 0) << text;
  const SafeTensors fa = ReadSafetensors(a), fb = ReadSafetensors(b), mean = ReadSafetensors(out);
  ASSERT_EQ(mean.tensors.size(), fa.tensors.size());
  size_t differing = 0;
  for (const auto& [name, t] : fa.tensors) {
    if (t.dtype != DType::F32 && t.dtype != DType::F16) continue;
    const std::vector<float> x = t.ToFloat(), y = fb.at(name).ToFloat(), m = mean.at(name).ToFloat();
    ASSERT_EQ(m.size(), x.size()) << name;
    for (size_t i = 0; i < m.size(); ++i) {
      ASSERT_NEAR(m[i], 0.5 * (x[i] + y[i]), 1e-3 * (1 + std::abs(x[i]) + std::abs(y[i]))) << name << "[" << i << "]";
      differing += x[i] != y[i];
    }
  }
  EXPECT_GT(differing, 1000u) << "the two seeds should give different weights";
  EXPECT_NE(mean.metadata.at("note").find("average of 2 model files"), std::string::npos);
  // Without --out, with a file of another architecture, or with a missing file: refused.
  ModelConfig other = ModelConfig::Named("fastmapglue");
  other.matcher.n_layers = 2;
  WriteInitialModel(dir + "/other.safetensors", other, 3);
  const std::string x = " --out " + dir + "/x.safetensors";
  for (const std::string& bad :
       {"model " + a + " --average " + b, "model " + a + " --average " + dir + "/other.safetensors" + x,
        "model " + a + " --average " + dir + "/none.safetensors" + x}) {
    EXPECT_EQ(test::RunCommand(Cli(bad), &text), 1) << bad;
    EXPECT_NE(text.find("mapglue: error:"), std::string::npos) << bad << ": " << text;
  }
  EXPECT_FALSE(fs::exists(dir + "/x.safetensors"));
}

TEST(Cli, DemoWritesItsOutputsAndRegistersASameModalityPair) {
  for (const std::string reference : {"map", "aerial"}) {
    const std::string dir = test::TempDir("cli-demo-" + reference);
    std::string out;
    // The map run uses the default method (the shipped model when installed, else SIFT); the
    // same-modality run pins SIFT, whose success on it is known.
    const std::string method = reference == "aerial" ? " --method sift" : "";
    ASSERT_EQ(test::RunCommand(Cli("demo --reference " + reference + method + " --out " + dir), &out), 0) << out;
    for (const char* file : {"matches.png", "overlay.png", "result.json"})
      EXPECT_TRUE(fs::exists(fs::path(dir) / file)) << file;
    for (const auto& entry : fs::directory_iterator(dir))
      EXPECT_EQ(entry.path().filename().string().find(".tmp"), std::string::npos) << "temporary file left behind";
    const auto result = ReadJson(dir + "/result.json");
    EXPECT_EQ(result["H_1_from_0"].size(), 3u);
    EXPECT_EQ(result["reference"], reference);
    if (reference == "aerial") {
      EXPECT_TRUE(result["success"].get<bool>()) << out;
      EXPECT_LT(result["corner_error_px"].get<double>(), 3.0) << out;
      EXPECT_GT(result["inliers"].get<int>(), 20);
    }
  }
}

TEST(Cli, AFailedDemoExitsThreeAndDrawsNoOverlay) {
  // A registered same-modality demo, then one that cannot register (ORB on a 96 x 96 map finds no
  // matches) into the same folder: exit 3, a null H, and no overlay (neither its own nor the first's).
  const std::string dir = test::TempDir("cli-demo-fails");
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli("demo --method sift --reference aerial --width 320 --height 240 --out " + dir), &out),
            0)
      << out;
  ASSERT_TRUE(fs::exists(dir + "/overlay.png"));
  EXPECT_EQ(test::RunCommand(Cli("demo --method orb --width 96 --height 96 --out " + dir), &out), 3) << out;
  const auto result = ReadJson(dir + "/result.json");
  EXPECT_FALSE(result["success"].get<bool>());
  EXPECT_TRUE(result["H_1_from_0"].is_null()) << result["H_1_from_0"];
  EXPECT_TRUE(result["corner_error_px"].is_null());
  EXPECT_FALSE(fs::exists(dir + "/overlay.png"));
  EXPECT_TRUE(fs::exists(dir + "/matches.png"));
}

TEST(Cli, RegistrationOptionsAreChecked) {
  const std::string dir = test::TempDir("cli-bad-registration");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"--rotations 3", "rotations must be 1, 2, 4 or 8"},
      {"--rotations 0", "rotations must be 1, 2, 4 or 8"},
      {"--rematch 9", "re-match passes must be in 0-8"},
      {"--ransac-sampler lo", "sampler must be uniform or prosac"},
      {"--ransac-refit -2", "refit scale must be >= 0"},
      {"--ransac-model similarity", "--ransac-model"},
      {"--refine-points maybe", "--refine-points"}};
  for (const auto& [bad, message] : cases) {
    std::string out;
    EXPECT_EQ(test::RunCommand(Cli("demo --method sift " + bad + " --out " + dir), &out), 1) << bad << ": " << out;
    EXPECT_NE(out.find(message), std::string::npos) << bad << ": " << out;
  }
}

TEST(Cli, UsageErrorsAndTinyImagesExitOne) {
  const std::string dir = test::TempDir("cli-usage");
  std::string out;
  EXPECT_EQ(test::RunCommand(Cli("demo --max-keypoints abc"), &out), 1) << out;
  EXPECT_EQ(test::RunCommand(Cli("match a.png"), &out), 1) << out;
  EXPECT_EQ(test::RunCommand(Cli("no-such-command"), &out), 1) << out;
  EXPECT_EQ(test::RunCommand(Cli("demo --reference foo"), &out), 1) << out;
  EXPECT_EQ(test::RunCommand(Cli("--help"), &out), 0) << out;
  EXPECT_EQ(test::RunCommand(Cli("match a.png b.png --out \"\""), &out), 1) << out;
  // eval checks every method and the output path before the first pair.
  ASSERT_EQ(test::RunCommand(Cli("synth --out " + dir + "/set --count 1 --width 96 --height 64"), &out), 0) << out;
  const std::string set = " --dataset aligned:" + dir + "/set/map," + dir + "/set/aerial --quiet";
  EXPECT_EQ(test::RunCommand(Cli("eval" + set + " --method sift,foo --out " + dir + "/r.json"), &out), 1) << out;
  EXPECT_NE(out.find("unknown method 'foo'"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(dir + "/r.json"));
  EXPECT_EQ(test::RunCommand(Cli("eval" + set + " --method sift --out " + dir), &out), 1) << out;
  EXPECT_NE(out.find("is a folder"), std::string::npos) << out;
  // 1 x 1, 2 x 2 and 1 x 300 images with the classical methods: an input error naming the file.
  const cv::Mat big(200, 240, CV_8UC3, cv::Scalar(90, 120, 30));
  SaveImage(dir + "/big.png", big);
  for (const cv::Size size : {cv::Size(1, 1), cv::Size(2, 2), cv::Size(1, 300)}) {
    const std::string tiny = dir + "/tiny" + std::to_string(size.width) + "x" + std::to_string(size.height) + ".png";
    SaveImage(tiny, cv::Mat(size, CV_8UC3, cv::Scalar::all(128)));
    for (const char* method : {"sift", "orb", "akaze"}) {
      EXPECT_EQ(test::RunCommand(Cli("match " + tiny + " " + dir + "/big.png --method " + std::string(method) +
                                     " --out " + dir + "/out"),
                                 &out),
                1)
          << method << ": " << out;
      EXPECT_NE(out.find(tiny), std::string::npos) << out;
      EXPECT_NE(out.find("too small"), std::string::npos) << out;
    }
  }
  // Scaled down below that by --max-side: the message gives the file's own size and the option.
  EXPECT_EQ(
      test::RunCommand(
          Cli("match " + dir + "/big.png " + dir + "/big.png --method sift --max-side 4 --out " + dir + "/out"), &out),
      1)
      << out;
  EXPECT_NE(out.find("big.png: 240 x 200 px, scaled down to 4 x 3 px by max_side"), std::string::npos) << out;
}

TEST(Cli, AFailedMatchLeavesNoPictureOfAnEarlierSuccess) {
  // A registered pair, then two black images into the same folder: the second result is a
  // failure ("not verified" or no homography), and the first run's overlay is gone.
  const std::string dir = test::TempDir("cli-stale");
  WriteShiftedPair(dir, 6, 4);
  SaveImage(dir + "/black.png", cv::Mat(240, 320, CV_8UC3, cv::Scalar::all(0)));
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli("match " + dir + "/a.png " + dir + "/b.png --method sift --out " + dir + "/o"), &out),
            0)
      << out;
  ASSERT_TRUE(fs::exists(dir + "/o/overlay.png"));
  ASSERT_EQ(
      test::RunCommand(Cli("match " + dir + "/black.png " + dir + "/black.png --method sift --out " + dir + "/o"), &out),
      0)
      << out;
  EXPECT_FALSE(ReadJson(dir + "/o/result.json")["success"].get<bool>());
  EXPECT_FALSE(fs::exists(dir + "/o/overlay.png"));
}

TEST(Cli, SynthWritesAlignedPairsOfTheGenerator) {
  const std::string dir = test::TempDir("cli-synth");
  fs::remove_all(dir);
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli("synth --out " + dir + " --count 2 --first-seed 7 --width 96 --height 64"), &out), 0)
      << out;
  // The files are the generator's scenes, seeds 7 and 8.
  for (uint64_t seed : {7, 8}) {
    SceneOptions o;
    o.size = cv::Size(96, 64);
    o.seed = seed;
    const SyntheticScene s = GenerateScene(o);
    const Image map = LoadImage(dir + "/map/s" + std::to_string(seed) + ".png");
    EXPECT_EQ(cv::norm(map.rgb, s.map, cv::NORM_INF), 0) << seed;
  }
  EXPECT_NE(test::RunCommand(Cli("synth --out " + dir + " --count 0"), &out), 0);
  EXPECT_NE(out.find("--count"), std::string::npos) << out;
}

TEST(Cli, BadInputIsAClearErrorNamingIt) {
  std::string out;
  EXPECT_EQ(test::RunCommand(Cli("eval --dataset srif:/no/such/folder --quiet"), &out), 1);
  EXPECT_NE(out.find("/no/such/folder"), std::string::npos) << out;
  EXPECT_EQ(test::RunCommand(Cli("eval --dataset nonsense --quiet"), &out), 1);
  EXPECT_NE(out.find("nonsense"), std::string::npos) << out;
  EXPECT_NE(test::RunCommand(Cli("eval --dataset srif:x --method nosuch --quiet"), &out), 0);
  EXPECT_NE(test::RunCommand(Cli("frobnicate"), &out), 0);

  // A CSV list pointing at an image that is not an image.
  const std::string dir = test::TempDir("cli-bad");
  std::ofstream(dir + "/broken.png") << "not a png";
  std::ofstream(dir + "/list.csv") << "broken.png,broken.png,1,0,0,0,1,0,0,0,1\n";
  EXPECT_EQ(test::RunCommand(Cli("eval --dataset csv:" + dir + "/list.csv --quiet --repeats 1"), &out), 1);
  EXPECT_NE(out.find("broken.png"), std::string::npos) << out;
  // A row naming a folder: said so, not "does not exist".
  fs::create_directories(dir + "/folder");
  std::ofstream(dir + "/folders.csv") << "folder,broken.png\n";
  EXPECT_EQ(test::RunCommand(Cli("eval --dataset csv:" + dir + "/folders.csv --quiet --repeats 1"), &out), 1);
  EXPECT_NE(out.find("folders.csv:1: image " + dir + "/folder is a folder, not an image file"), std::string::npos)
      << out;
}

TEST(Cli, EvalOnRealPairsWritesTheDocumentedJson) {
  MAPGLUE_REQUIRE_SHARED(srif, "srif/Optical-Optical");
  const std::string json_path = test::TempDir("cli-eval") + "/sift.json";
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli("eval --dataset srif:" + srif +
                                 " --method sift --difficulty easy,hard --repeats 1 --pairs 1-4 --quiet --out " +
                                 json_path),
                             &out),
            0)
      << out;
  EXPECT_NE(out.find("easy@3"), std::string::npos) << out;
  const auto j = ReadJson(json_path);
  EXPECT_EQ(j["method"], "sift");
  EXPECT_EQ(j["pairs"].size(), 8u);
  for (const char* level : {"easy", "hard"})
    for (const char* key : {"auc@3", "auc@5", "auc@10", "correct@3", "correct@5", "correct@10", "matches", "seconds"})
      EXPECT_TRUE(j["summary"][level].contains(key)) << level << " " << key;
  EXPECT_EQ(j["options"]["repeats"], 1);
  EXPECT_EQ(j["options"]["max_side"], 640);
}

// --preset match scores what `mapglue match` does: its estimator, per-member rotations, the
// re-match, refinements and verification, recorded in the JSON; a flag given explicitly wins.
TEST(Cli, EvalPresetMatchTakesMatchsSettingsAndExplicitFlagsOverrideIt) {
  MAPGLUE_REQUIRE_SHARED(srif, "srif/Optical-Optical");
  const std::string dir = test::TempDir("cli-eval-preset");
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli("eval --dataset srif:" + srif + " --preset match --method sift --difficulty easy " +
                                 "--repeats 1 --pairs 1-2 --quiet --out " + dir + "/preset.json"),
                             &out),
            0)
      << out;
  const auto j = ReadJson(dir + "/preset.json");
  const auto& o = j["options"];
  EXPECT_EQ(o["preset"], "match");
  EXPECT_EQ(o["ransac"]["model"], "affine");
  EXPECT_EQ(o["ransac"]["threshold"], 5.0);
  EXPECT_EQ(o["rotations"], -1);
  EXPECT_EQ(o["stop_nfa"], -300.0);
  EXPECT_EQ(o["rematch"], 1);
  EXPECT_EQ(o["refine"], true);
  EXPECT_EQ(o["verify"], true);
  EXPECT_EQ(o["verify_min_inliers"], 10);
  ASSERT_EQ(test::RunCommand(Cli("eval --dataset srif:" + srif + " --preset match --method sift --difficulty easy " +
                                 "--repeats 1 --pairs 1 --rotations 2 --refine off --verify off --quiet --out " + dir +
                                 "/override.json"),
                             &out),
            0)
      << out;
  const auto k = ReadJson(dir + "/override.json")["options"];
  EXPECT_EQ(k["rotations"], 2);
  EXPECT_EQ(k["refine"], false);
  EXPECT_EQ(k["verify"], false);
  EXPECT_EQ(k["ransac"]["model"], "affine");
  // Without the preset, the paper's protocol.
  ASSERT_EQ(test::RunCommand(Cli("eval --dataset srif:" + srif + " --method sift --difficulty easy --repeats 1 " +
                                 "--pairs 1 --quiet --out " + dir + "/paper.json"),
                             &out),
            0)
      << out;
  const auto p = ReadJson(dir + "/paper.json")["options"];
  EXPECT_TRUE(p["preset"].is_null());
  EXPECT_EQ(p["ransac"]["model"], "homography");
  EXPECT_EQ(p["verify"], false);
  EXPECT_EQ(p["rotations"], 1);
}

TEST(Cli, ExtractWritesKeypointsDescriptorsAndDenseMaps) {
  MAPGLUE_REQUIRE_FIXTURE(fixture, "superpoint.safetensors");
  const std::string dir = test::TempDir("cli-extract");
  // A weights-only file, as a converted checkpoint would be.
  SafeTensors weights;
  for (const auto& [name, t] : fixture->tensors)
    if (name.rfind("conv", 0) == 0) weights.tensors[name] = t;
  WriteSafetensors(dir + "/sp.safetensors", weights);
  SceneOptions scene;
  scene.size = {300, 200};
  SaveImage(dir + "/aerial.png", GenerateScene(scene).aerial);

  std::string out;
  ASSERT_EQ(test::RunCommand(Cli("extract " + dir + "/aerial.png --method ses --weights " + dir +
                                 "/sp.safetensors --max-keypoints 500 --dense --out " + dir + "/f.safetensors"),
                             &out),
            0)
      << out;
  const SafeTensors f = ReadSafetensors(dir + "/f.safetensors");
  const int64_t n = f.at("keypoints").shape[0];
  EXPECT_GT(n, 50);
  EXPECT_LE(n, 500);
  EXPECT_EQ(f.at("keypoints").shape, (std::vector<int64_t>{n, 2}));
  EXPECT_EQ(f.at("scores").shape, (std::vector<int64_t>{n}));
  EXPECT_EQ(f.at("descriptors").shape, (std::vector<int64_t>{n, 256}));
  EXPECT_EQ(f.at("scores_dense").shape, (std::vector<int64_t>{200, 296}));  // 8 * floor(W / 8)
  EXPECT_EQ(f.at("descriptors_dense").shape, (std::vector<int64_t>{256, 25, 37}));
  EXPECT_EQ(f.at("saliency_dense").shape, (std::vector<int64_t>{200, 296}));
  EXPECT_EQ(f.metadata.at("method"), "ses");

  // Run on a smaller network input: keypoints still in the input's pixels.
  ASSERT_EQ(test::RunCommand(Cli("extract " + dir + "/aerial.png --method superpoint --max-side 150 --weights " +
                                 dir + "/sp.safetensors --out " + dir + "/g.safetensors"),
                             &out),
            0)
      << out;
  const std::vector<float> xy = ReadSafetensors(dir + "/g.safetensors").at("keypoints").ToFloat();
  ASSERT_FALSE(xy.empty());
  EXPECT_GT(*std::max_element(xy.begin(), xy.end()), 200.f);

  EXPECT_EQ(test::RunCommand(Cli("extract " + dir + "/aerial.png --weights " + dir + "/missing.safetensors --out " +
                                 dir + "/h.safetensors"),
                             &out),
            1);
  EXPECT_NE(out.find("missing.safetensors"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(dir + "/h.safetensors"));
}

// A model file with initial (untrained) weights: enough to exercise the whole learned path.
std::string InitialModel(const std::string& dir, const std::string& name) {
  const std::string path = dir + "/" + name + ".safetensors";
  ModelConfig config = ModelConfig::Named(name);
  config.matcher.n_layers = 2;
  WriteInitialModel(path, config, 1);
  return path;
}

TEST(Cli, MatchWritesMatchesHomographyAndPictures) {
  const std::string dir = test::TempDir("cli-match");
  WriteShiftedPair(dir, 12, -7);

  std::string out;
  // A classical method: the translation must come back, in the input images' pixels. First with
  // the paper's estimator (homography at 1.5 px, no refit), whose estimate the refinement improves.
  ASSERT_EQ(test::RunCommand(Cli("match " + dir + "/a.png " + dir + "/b.png --method sift --max-side 160 " +
                                 "--ransac-model homography --ransac-threshold 1.5 --ransac-refit 0 --out " + dir +
                                 "/sift"),
                             &out),
            0)
      << out;
  auto result = ReadJson(dir + "/sift/result.json");
  ASSERT_TRUE(result["success"].get<bool>()) << out;
  EXPECT_NEAR(result["H_1_from_0"][0][2].get<double>(), 12.0, 1.0);
  EXPECT_NEAR(result["H_1_from_0"][1][2].get<double>(), -7.0, 1.0);
  EXPECT_EQ(result["options"]["max_side"], 160);
  // Matched at 160 px, refined at the 320 px input: the translation to a fraction of a pixel. The
  // refinement keeps its input when that already scores best (on this scene the 1.5 px estimate
  // is 0.12 px off and the refined one scores 0.001 lower), so what is pinned is that it ran at
  // the input resolution and the result is within 0.3 px either way.
  ASSERT_TRUE(result["refinement"].is_object()) << result.dump(1);
  EXPECT_GT(result["refinement"]["samples"].get<int>(), 1000) << result["refinement"].dump();
  EXPECT_NEAR(result["H_1_from_0"][0][2].get<double>(), 12.0, 0.3);
  EXPECT_NEAR(result["H_1_from_0"][1][2].get<double>(), -7.0, 0.3);
  EXPECT_EQ(result["rotation"]["candidates"].size(), 1u);  // classical: no rotation search by default
  for (const char* file : {"matches.csv", "matches.png", "overlay.png", "result.json"})
    EXPECT_TRUE(fs::exists(dir + "/sift/" + file)) << file;
  EXPECT_EQ(result["options"]["ransac"]["model"], "homography");
  // The default estimator (affine at 5 px, refit at 8 px) is as precise before any refinement.
  ASSERT_EQ(test::RunCommand(Cli("match " + dir + "/a.png " + dir + "/b.png --method sift --max-side 160 --refine off " +
                                 "--out " + dir + "/sift-affine"),
                             &out),
            0)
      << out;
  const auto affine = ReadJson(dir + "/sift-affine/result.json");
  ASSERT_TRUE(affine["success"].get<bool>()) << out;
  EXPECT_EQ(affine["options"]["ransac"]["model"], "affine");
  EXPECT_EQ(affine["options"]["ransac"]["threshold"], 5.0);
  EXPECT_EQ(affine["H_1_from_0"][2][0].get<double>(), 0.0);
  EXPECT_EQ(affine["H_1_from_0"][2][1].get<double>(), 0.0);
  EXPECT_NEAR(affine["H_1_from_0"][0][2].get<double>(), 12.0, 0.3);
  EXPECT_NEAR(affine["H_1_from_0"][1][2].get<double>(), -7.0, 0.3);
  // An ensemble names its winner and every candidate.
  ASSERT_EQ(test::RunCommand(Cli("match " + dir + "/a.png " + dir + "/b.png --method orb+sift --max-side 160 --out " +
                                 dir + "/both"),
                             &out),
            0)
      << out;
  const auto both = ReadJson(dir + "/both/result.json");
  ASSERT_TRUE(both["ensemble"].is_object()) << both.dump(1);
  EXPECT_EQ(both["ensemble"]["candidates"].size(), 2u);
  EXPECT_TRUE(both["success"].get<bool>());
  std::ifstream csv(dir + "/sift/matches.csv");
  std::string header, row;
  std::getline(csv, header);
  EXPECT_EQ(header, "x0,y0,x1,y1,score,inlier");
  ASSERT_TRUE(std::getline(csv, row));
  // Coordinates are in the 320 px input, not the 160 px matching size.
  double x0, y0, x1, y1;
  char comma;
  std::istringstream(row) >> x0 >> comma >> y0 >> comma >> x1 >> comma >> y1;
  EXPECT_LT(std::abs((x1 - x0) - 12.0) + std::abs((y1 - y0) + 7.0), 60.0);

  // The learned path with an untrained model runs end to end; success is not expected.
  const std::string model = InitialModel(dir, "fastmapglue");
  ASSERT_EQ(test::RunCommand(Cli("match " + dir + "/a.png " + dir + "/b.png --method fastmapglue --model " + model +
                                 " --max-keypoints 256 --out " + dir + "/fast"),
                             &out),
            0)
      << out;
  result = ReadJson(dir + "/fast/result.json");
  EXPECT_EQ(result["method"], "fastmapglue");
  EXPECT_TRUE(result.contains("success"));
  EXPECT_TRUE(fs::exists(dir + "/fast/matches.csv"));

  // No model installed and none given, a missing image, a semantic model without MobileSAM.
  EXPECT_EQ(test::RunCommand(Cli("match " + dir + "/a.png " + dir + "/missing.png --method sift --out " + dir + "/x"),
                             &out),
            1);
  EXPECT_NE(out.find("missing.png"), std::string::npos) << out;
  const std::string semantic_model = InitialModel(dir, "mapglue");
  EXPECT_EQ(test::RunCommand(Cli("match " + dir + "/a.png " + dir + "/b.png --method mapglue --model " +
                                 semantic_model + " --out " + dir + "/y"),
                             &out),
            1);
  EXPECT_NE(out.find("semantic_weights"), std::string::npos) << out;
  EXPECT_EQ(test::RunCommand(Cli("match " + dir + "/a.png " + dir + "/b.png --method mapglue --model " +
                                 semantic_model + " --semantic " + dir + "/no-sam.safetensors --out " + dir + "/y"),
                             &out),
            1);
  EXPECT_NE(out.find("no-sam.safetensors"), std::string::npos) << out;
}

TEST(Cli, ResultsSayWhatRanAndRefuseWhatCannotRun) {
  const std::string dir = test::TempDir("cli-honest");
  WriteShiftedPair(dir, 6, 4);
  SaveImage(dir + "/black.png", cv::Mat(240, 320, CV_8UC3, cv::Scalar::all(0)));
  const std::string a = dir + "/a.png ", b = dir + "/b.png ";
  std::string out;

  // A failure has no homography: null, not the identity; a classical method ran no model file.
  ASSERT_EQ(test::RunCommand(Cli("match " + dir + "/black.png " + dir + "/black.png --method sift --out " + dir + "/f"),
                             &out),
            0)
      << out;
  auto result = ReadJson(dir + "/f/result.json");
  EXPECT_FALSE(result["success"].get<bool>());
  EXPECT_TRUE(result["H_1_from_0"].is_null()) << result["H_1_from_0"];
  EXPECT_TRUE(result["options"]["model"].is_null());
  EXPECT_GE(result["options"]["threads"].get<int>(), 1);

  // An ablation of Table V runs from a model file under its own name; one needing semantic
  // descriptors the model was not trained with is refused.
  const std::string model = InitialModel(dir, "fastmapglue");
  ASSERT_EQ(test::RunCommand(Cli("match " + a + b + "--method fastmapglue-superpoint --model " + model +
                                 " --max-keypoints 128 --out " + dir + "/ablation"),
                             &out),
            0)
      << out;
  result = ReadJson(dir + "/ablation/result.json");
  EXPECT_EQ(result["options"]["extractor"], "superpoint");  // plain NMS, not SES
  EXPECT_EQ(result["options"]["model"], model);
  EXPECT_EQ(test::RunCommand(Cli("match " + a + b + "--method mapglue-nograph --model " + model + " --out " + dir + "/x"),
                             &out),
            1)
      << out;
  EXPECT_NE(out.find("needs semantic descriptors"), std::string::npos) << out;
  // A semantic encoder that does not exist is refused, whatever the method.
  EXPECT_EQ(test::RunCommand(Cli("match " + a + b + "--method fastmapglue --model " + model + " --semantic " + dir +
                                 "/nonexistent.safetensors --out " + dir + "/x"),
                             &out),
            1)
      << out;
  EXPECT_NE(out.find("nonexistent.safetensors"), std::string::npos) << out;
  // The installed default weights are recorded by their path.
  const std::string installed = DefaultModelPath("fastmapglue");
  if (!installed.empty()) {
    ASSERT_EQ(test::RunCommand(Cli("match " + a + b + "--method fastmapglue --max-keypoints 128 --rotations 1 --out " +
                                   dir + "/installed"),
                               &out),
              0)
        << out;
    EXPECT_EQ(ReadJson(dir + "/installed/result.json")["options"]["model"], installed);
  }
  // extract takes a model file's SuperPoint (the superpoint. prefix), as eval's ses-mnn does.
  ASSERT_EQ(test::RunCommand(Cli("extract " + dir + "/a.png --weights " + model + " --max-keypoints 64 --out " + dir +
                                 "/kp.safetensors"),
                             &out),
            0)
      << out;
  EXPECT_GT(ReadSafetensors(dir + "/kp.safetensors").at("keypoints").shape[0], 0);

  // MAPGLUE_THREADS must be a number.
  EXPECT_EQ(test::RunCommand("MAPGLUE_THREADS=abc " + Cli("info"), &out), 1) << out;
  EXPECT_NE(out.find("MAPGLUE_THREADS"), std::string::npos) << out;
  EXPECT_EQ(test::RunCommand("MAPGLUE_THREADS=0 " + Cli("info"), &out), 1) << out;
  // So must MAPGLUE_TENSOR_CACHE_MB; 0 turns the cache off and is accepted.
  EXPECT_EQ(test::RunCommand("MAPGLUE_TENSOR_CACHE_MB=lots " + Cli("info"), &out), 1) << out;
  EXPECT_NE(out.find("MAPGLUE_TENSOR_CACHE_MB"), std::string::npos) << out;
  EXPECT_EQ(test::RunCommand("MAPGLUE_TENSOR_CACHE_MB=0 " + Cli("info"), &out), 0) << out;

  // A csv: row without the 9 numbers is an aligned pair, evaluated like the others.
  std::ofstream(dir + "/list.csv") << "a.png,a.png\nb.png,b.png,1,0,0,0,1,0,0,0,1\n";
  EXPECT_EQ(test::RunCommand(Cli("eval --dataset csv:" + dir +
                                 "/list.csv --method sift --difficulty easy --repeats 1 --quiet"),
                             &out),
            0)
      << out;

  // QGIS .points hold map coordinates: without --ref (the reference that converts them) refused.
  std::ofstream points(dir + "/gcp.points");
  points << "mapX,mapY,sourceX,sourceY,enable,dX,dY,residual\n";
  for (int i = 0; i < 8; ++i)
    points << 500000 + 10 * i << "," << 4000000 - 7 * (i % 3) << "," << 10 * i + 5 << "," << -(7 * (i % 3) + 5)
           << ",1,0,0,0\n";
  points.close();
  EXPECT_EQ(test::RunCommand(Cli("annotate coarse --points " + dir + "/gcp.points --out " + dir + "/H.json"), &out), 1)
      << out;
  EXPECT_NE(out.find("--ref"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(dir + "/H.json"));
}

// A training configuration over two synthetic pairs in `dir`/set; `extra` adds or overrides keys.
std::string TrainConfigFile(const std::string& dir, int size, const nlohmann::json& extra) {
  std::string out;
  if (!fs::exists(dir + "/set/aerial")) {
    EXPECT_EQ(test::RunCommand(Cli("synth --out " + dir + "/set --count 2 --width 320 --height 256"), &out), 0) << out;
  }
  nlohmann::json c = {
      {"data",
       {{"sources", {{{"spec", "aligned:" + dir + "/set/map," + dir + "/set/aerial"}, {"weight", 1}, {"pairs", "1-2"}}}},
        {"size", size},
        {"workers", 1}}},
      {"model", {{"name", "fastmapglue"}, {"matcher", {{"n_layers", 2}, {"descriptor_dim", 64}}}}},
      {"keypoints", 128},
      {"batch_size", 2},
      {"micro_batch", 1},
      {"steps", 3},
      {"val_every", 0}};
  c.merge_patch(extra);
  const std::string path = dir + "/config-" + std::to_string(std::hash<std::string>()(extra.dump())) + ".json";
  std::ofstream(path) << c.dump(1);
  return path;
}

TEST(Cli, TrainStopsWithinSecondsOfSigtermAndRefusesBadRuns) {
  const std::string dir = test::TempDir("cli-train");
  fs::remove_all(dir + "/run");
  std::string out;
  // Steps of several seconds (larger views, four pairs a step): SIGTERM a second into the second
  // step must end the run well before that step would end, with the first step's checkpoint.
  const std::string slow = TrainConfigFile(
      dir, 192, {{"keypoints", 256}, {"batch_size", 4}, {"steps", 1000}, {"checkpoint_every", 1000}});
  const std::string script = "M=" + std::string(MAPGLUE_CLI) + "; R=" + dir + "/run; $M train --config " + slow +
                             " --out $R > " + dir + "/train.log 2>&1 & pid=$!; "
                             "for i in $(seq 3000); do [ -f $R/log.csv ] && [ $(wc -l < $R/log.csv) -ge 2 ] && break; "
                             "sleep 0.1; done; sleep 1; t0=$(date +%s%N); kill -TERM $pid; wait $pid; rc=$?; "
                             "t1=$(date +%s%N); echo rc=$rc ms=$(( (t1 - t0) / 1000000 ))";
  ASSERT_EQ(test::RunCommand("bash -c '" + script + "'", &out), 0) << out;
  int rc = -1, ms = -1;
  ASSERT_EQ(std::sscanf(out.substr(out.find("rc=")).c_str(), "rc=%d ms=%d", &rc, &ms), 2) << out;
  std::ifstream log(dir + "/run/log.csv");
  std::string header, first;
  std::getline(log, header), std::getline(log, first);
  int rows = 1;
  for (std::string line; std::getline(log, line);) ++rows;
  // log.csv: step,loss,...,grad_norm,seconds,...: the 11th field is the step's time.
  std::vector<std::string> fields;
  std::stringstream row(first);
  for (std::string f; std::getline(row, f, ',');) fields.push_back(f);
  ASSERT_GE(fields.size(), 11u) << first;
  const double step_seconds = std::stod(fields[10]);
  EXPECT_EQ(rc, 0) << out;
  // Without the checks inside a step, the stop would wait for the rest of it (step_seconds - 1).
  EXPECT_LT(ms, std::max(3000.0, 500 * step_seconds)) << "a step takes " << step_seconds << " s";
  std::ifstream text(dir + "/train.log");
  const std::string printed((std::istreambuf_iterator<char>(text)), std::istreambuf_iterator<char>());
  EXPECT_NE(printed.find("stopped by signal at step " + std::to_string(rows)), std::string::npos) << printed;
  ASSERT_TRUE(fs::exists(dir + "/run/checkpoint.pt"));

  // --resume with a truncated checkpoint: the file named, exit 1.
  fs::create_directories(dir + "/cut");
  fs::copy_file(dir + "/run/config.json", dir + "/cut/config.json", fs::copy_options::overwrite_existing);
  {
    const std::vector<char> bytes = ReadFileBytes(dir + "/run/checkpoint.pt");
    std::ofstream(dir + "/cut/checkpoint.pt", std::ios::binary).write(bytes.data(), bytes.size() / 2);
  }
  EXPECT_EQ(test::RunCommand(Cli("train --resume --out " + dir + "/cut"), &out), 1) << out;
  EXPECT_NE(out.find("checkpoint.pt: truncated or corrupt checkpoint"), std::string::npos) << out;

  // --out a file; a config naming an unknown model or a fractional step count.
  std::ofstream(dir + "/afile") << "x";
  const std::string quick = TrainConfigFile(dir, 96, nlohmann::json::object());
  EXPECT_EQ(test::RunCommand(Cli("train --config " + quick + " --out " + dir + "/afile"), &out), 1) << out;
  EXPECT_NE(out.find("is a file"), std::string::npos) << out;
  const std::string foo = TrainConfigFile(dir, 96, {{"model", {{"name", "foo"}}}});
  EXPECT_EQ(test::RunCommand(Cli("train --config " + foo + " --out " + dir + "/foo"), &out), 1) << out;
  EXPECT_NE(out.find("model.name 'foo' (known: fastmapglue"), std::string::npos) << out;
  const std::string fraction = TrainConfigFile(dir, 96, {{"steps", 2.5}});
  EXPECT_EQ(test::RunCommand(Cli("train --config " + fraction + " --out " + dir + "/fraction"), &out), 1) << out;
  EXPECT_NE(out.find("'steps' must be an integer"), std::string::npos) << out;

  // A divergent run (lr 1e308) ends with a message naming the step, not libtorch's trace.
  fs::remove_all(dir + "/diverged");
  const std::string divergent = TrainConfigFile(dir, 96, {{"lr", 1e308}});
  EXPECT_EQ(test::RunCommand(Cli("train --config " + divergent + " --out " + dir + "/diverged"), &out), 1) << out;
  EXPECT_NE(out.find("training diverged at step "), std::string::npos) << out;
  EXPECT_EQ(out.find("Exception raised from"), std::string::npos) << out;
}

TEST(Cli, TrainStopsDuringValidationWithACheckpoint) {
  const std::string dir = test::TempDir("cli-train-val");
  fs::remove_all(dir + "/run");
  // Validation after every step, of many cells (2 pairs x 3 difficulties x 40 repeats: minutes
  // here); SIGTERM a second into the first pass. The pass is abandoned (no val.csv row), the run
  // ends with step 1's checkpoint, and the temporary validation model is gone.
  const std::string config = TrainConfigFile(dir, 96,
                                             {{"steps", 1000},
                                              {"checkpoint_every", 1000},
                                              {"val_every", 1},
                                              {"val_dataset", "aligned:" + dir + "/set/map," + dir + "/set/aerial"},
                                              {"val_pairs", "1-2"},
                                              {"val_repeats", 40},
                                              {"val_keypoints", 128}});
  const std::string script = "M=" + std::string(MAPGLUE_CLI) + "; R=" + dir + "/run; $M train --config " + config +
                             " --out $R > " + dir +
                             "/train.log 2>&1 & pid=$!; "
                             "for i in $(seq 3000); do [ -f $R/val-model.safetensors ] && break; sleep 0.1; done; "
                             "sleep 1; t0=$(date +%s%N); kill -TERM $pid; wait $pid; rc=$?; "
                             "t1=$(date +%s%N); echo rc=$rc ms=$(( (t1 - t0) / 1000000 ))";
  std::string out;
  ASSERT_EQ(test::RunCommand("bash -c '" + script + "'", &out), 0) << out;
  int rc = -1, ms = -1;
  ASSERT_EQ(std::sscanf(out.substr(out.find("rc=")).c_str(), "rc=%d ms=%d", &rc, &ms), 2) << out;
  std::ifstream text(dir + "/train.log");
  const std::string printed((std::istreambuf_iterator<char>(text)), std::istreambuf_iterator<char>());
  EXPECT_EQ(rc, 0) << printed;
  EXPECT_NE(printed.find("stopped by signal at step 1,"), std::string::npos) << printed;
  // Without the check between cells the pass would run to its end (and write val.csv) first.
  EXPECT_FALSE(fs::exists(dir + "/run/val.csv")) << "the validation pass ran to its end before stopping";
  EXPECT_LT(ms, 10000) << printed;
  EXPECT_FALSE(fs::exists(dir + "/run/val-model.safetensors"));
  ASSERT_TRUE(fs::exists(dir + "/run/checkpoint.pt"));
  std::ifstream log(dir + "/run/log.csv");
  int lines = 0;
  for (std::string line; std::getline(log, line);) ++lines;
  EXPECT_EQ(lines, 2) << "log.csv: a header and step 1";
}

TEST(Cli, MapGlueWithSemanticWeightsRunsAndSaysWhichItUses) {
  // The TinyViT fixture holds MobileSAM-named encoder weights (random ones): enough to run the path.
  const std::string sam = test::SharedFixturePath("tinyvit.safetensors");
  if (sam.empty()) GTEST_SKIP() << test::AbsentFromShared("fixtures/tinyvit.safetensors");
  const std::string dir = test::TempDir("cli-mapglue");
  SceneOptions scene;
  scene.size = {256, 192};
  const SyntheticScene s = GenerateScene(scene);
  SaveImage(dir + "/map.png", s.map);
  SaveImage(dir + "/aerial.png", s.aerial);
  const std::string model = InitialModel(dir, "mapglue");
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli("match " + dir + "/aerial.png " + dir + "/map.png --method mapglue --model " + model +
                                 " --semantic " + sam + " --max-keypoints 128 --out " + dir + "/m"),
                             &out),
            0)
      << out;
  EXPECT_NE(out.find(sam), std::string::npos) << out;
  const auto result = ReadJson(dir + "/m/result.json");
  EXPECT_EQ(result["options"]["semantic_weights"], sam);
  EXPECT_NE(result["options"]["extractor"].get<std::string>().find("mobilesam"), std::string::npos);

  // extract --semantic adds d_sem and the dense embedding.
  SafeTensors sp;
  for (const auto& [name, t] : ReadSafetensors(model).tensors)
    if (name.rfind("superpoint.", 0) == 0) sp.tensors[name.substr(11)] = t;
  WriteSafetensors(dir + "/sp.safetensors", sp);
  ASSERT_EQ(test::RunCommand(Cli("extract " + dir + "/aerial.png --weights " + dir + "/sp.safetensors --semantic " +
                                 sam + " --dense --max-keypoints 64 --out " + dir + "/f.safetensors"),
                             &out),
            0)
      << out;
  const SafeTensors f = ReadSafetensors(dir + "/f.safetensors");
  const int64_t n = f.at("keypoints").shape[0];
  EXPECT_EQ(f.at("semantic").shape, (std::vector<int64_t>{n, 256}));
  EXPECT_EQ(f.at("semantic_dense").shape, (std::vector<int64_t>{256, 64, 64}));
  // d_sem rows are unit vectors.
  const std::vector<float> d = f.at("semantic").ToFloat();
  double norm = 0;
  for (int i = 0; i < 256; ++i) norm += d[i] * d[i];
  EXPECT_NEAR(norm, 1.0, 1e-4);
}

}  // namespace
}  // namespace mapglue
