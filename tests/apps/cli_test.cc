// The mapglue program end to end: exit codes, messages, outputs.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "mapglue/core/safetensors.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/io/image.h"
#include "test_util.h"

namespace mapglue {
namespace {

namespace fs = std::filesystem;

std::string Cli(const std::string& args) { return std::string(MAPGLUE_CLI) + " " + args; }

nlohmann::json ReadJson(const std::string& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

TEST(Cli, InfoPrintsVersionsThreadsAndDevices) {
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli("info"), &out), 0) << out;
  for (const char* key : {"libtorch", "opencv", "gdal", "torch threads", "BLAS", "devices"})
    EXPECT_NE(out.find(key), std::string::npos) << key << " missing in:\n" << out;
}

TEST(Cli, DemoWritesItsOutputsAndRegistersASameModalityPair) {
  for (const std::string reference : {"map", "aerial"}) {
    const std::string dir = test::TempDir("cli-demo-" + reference);
    std::string out;
    ASSERT_EQ(test::RunCommand(Cli("demo --reference " + reference + " --out " + dir), &out), 0) << out;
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

TEST(Cli, ExtractWritesKeypointsDescriptorsAndDenseMaps) {
  const std::string shared = test::SharedDir();
  if (shared.empty()) GTEST_SKIP() << "../shared/fixtures is absent; skipped";
  const std::string dir = test::TempDir("cli-extract");
  // A weights-only file, as a converted checkpoint would be.
  SafeTensors weights;
  for (const auto& [name, t] : ReadSafetensors(shared + "/fixtures/superpoint.safetensors").tensors)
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

}  // namespace
}  // namespace mapglue
