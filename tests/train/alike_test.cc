#include "mapglue/train/alike.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/features/superpoint.h"
#include "test_util.h"

namespace mapglue {
namespace {

// The tensors of a freshly initialised ALNet of `kind`, as a checkpoint would hold them.
SafeTensors RandomCheckpoint(const std::string& kind) {
  torch::manual_seed(3);
  ALNet net(AlikeConfig::Named(kind));
  SafeTensors file;
  SaveStateDict(*net, &file);
  file.source = "random-" + kind + ".pth";
  return file;
}

// Expects `f` to throw an Error whose message contains every one of `parts`.
template <typename F>
void ExpectError(F&& f, const std::vector<std::string>& parts) {
  try {
    f();
    FAIL() << "no error";
  } catch (const Error& e) {
    for (const auto& part : parts) EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
  }
}

std::string AlikePath(const std::string& kind) {
  const std::string shared = test::SharedDir();
  const std::string path = shared + "/weights/alike/alike-" + kind + ".pth";
  return !shared.empty() && std::filesystem::exists(path) ? path : "";
}

TEST(Alike, ConfigurationsByNameAndByShape) {
  EXPECT_EQ(AlikeConfig::Named("t").dim, 64);
  EXPECT_EQ(AlikeConfig::Named("alike-s").c3, 48);
  EXPECT_FALSE(AlikeConfig::Named("l").single_head);
  ExpectError([] { AlikeConfig::Named("alike-x"); }, {"alike-x", "alike-t"});
  for (const char* kind : {"alike-t", "alike-s", "alike-n", "alike-l"})
    EXPECT_EQ(AlikeConfig::Infer(RandomCheckpoint(kind)).name, kind);
  SafeTensors junk;
  junk.source = "junk.pth";
  ExpectError([&] { AlikeConfig::Infer(junk); }, {"junk.pth", "not an ALIKE checkpoint"});
}

TEST(Alike, LoadingIsStrictAndNamesTheTensor) {
  const SafeTensors good = RandomCheckpoint("alike-t");
  EXPECT_NO_THROW(LoadAlike(good));
  SafeTensors missing = good;
  missing.tensors.erase("block3.bn2.running_var");
  ExpectError([&] { LoadAlike(missing); }, {"random-alike-t.pth", "missing tensor 'block3.bn2.running_var'"});
  SafeTensors misshaped = good;
  misshaped.tensors["conv4.weight"] = TensorData::FromFloat(std::vector<float>(16 * 32), {16, 32, 1, 1});
  ExpectError([&] { LoadAlike(misshaped, "alike-t"); }, {"'conv4.weight' has shape [16, 32, 1, 1]"});
  SafeTensors extra = good;
  extra.tensors["convhead1.weight"] = TensorData::FromFloat(std::vector<float>(64 * 64), {64, 64, 1, 1});
  ExpectError([&] { LoadAlike(extra, "alike-t"); }, {"unexpected tensor 'convhead1.weight'"});
  // A checkpoint of one configuration under the name of another.
  ExpectError([&] { LoadAlike(good, "alike-s"); }, {"random-alike-t.pth", "block3.conv1.weight"});
}

TEST(Alike, OutputShapesRangesAndUnitDescriptors) {
  ALNet net = LoadAlike(RandomCheckpoint("alike-l"));
  torch::NoGradGuard no_grad;
  // 50 x 70 is no multiple of 32: padded inside, cropped back.
  const torch::Tensor image = torch::rand({2, 3, 50, 70});
  const auto [scores, descriptors] = net->forward(image);
  EXPECT_EQ(scores.sizes(), (c10::IntArrayRef{2, 50, 70}));
  EXPECT_EQ(descriptors.sizes(), (c10::IntArrayRef{2, 128, 50, 70}));
  EXPECT_GT(scores.min().item<float>(), 0);
  EXPECT_LT(scores.max().item<float>(), 1);
  EXPECT_LT((descriptors.norm(2, 1) - 1).abs().max().item<float>(), 1e-5);
  // The batch is processed image by image alike.
  const auto [s1, d1] = net->forward(image.slice(0, 1, 2));
  EXPECT_LT((s1[0] - scores[1]).abs().max().item<float>(), 1e-5);
}

TEST(Alike, ShippedWeightsMatchARotatedView) {
  // A check of the architecture against the published weights (a wrong layer gives unrepeatable
  // features): keypoints and descriptors of a synthetic aerial image and of its copy rotated by 15
  // degrees, mutual nearest neighbours, the fraction within 3 px of the true position.
  for (const char* kind : {"t", "s", "n", "l"}) {
    const std::string path = AlikePath(kind);
    if (path.empty()) GTEST_SKIP() << "ALIKE weights (../shared/weights/alike) are absent; skipped";
    ALNet net = LoadAlike(path);
    EXPECT_EQ(net->config().name, std::string("alike-") + kind);
    SceneOptions so;
    so.size = cv::Size(192, 160);
    so.seed = 5;
    const cv::Mat image0 = GenerateScene(so).aerial;
    const cv::Matx23d rot = cv::getRotationMatrix2D(cv::Point2f(95.5f, 79.5f), 15, 1.0);
    cv::Mat image1;
    cv::warpAffine(image0, image1, rot, image0.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
    torch::NoGradGuard no_grad;
    auto extract = [&](const cv::Mat& rgb) {
      const auto [scores, descriptors] = net->forward(RgbToTensor(rgb));
      const torch::Tensor kept = SimpleNms(scores, 2)[0];
      const torch::Tensor kp = SelectKeypoints(kept, 0.05, 8, 300).first;  // (x, y)
      const torch::Tensor xy = kp.to(torch::kLong);
      const torch::Tensor d = descriptors[0].index({torch::indexing::Slice(), xy.select(1, 1), xy.select(1, 0)}).t();
      return std::make_pair(kp, d);
    };
    const auto [k0, d0] = extract(image0);
    const auto [k1, d1] = extract(image1);
    ASSERT_GT(k0.size(0), 50) << kind;
    EXPECT_LT((d0.norm(2, 1) - 1).abs().max().item<float>(), 1e-5);
    const torch::Tensor sim = torch::matmul(d0, d1.t());
    const torch::Tensor j = sim.argmax(1), i_of_j = sim.argmax(0);
    const torch::Tensor mutual = i_of_j.index_select(0, j) == torch::arange(k0.size(0));
    // Project keypoints of image 0 into image 1 with the rotation.
    const torch::Tensor r = torch::tensor({rot(0, 0), rot(0, 1), rot(1, 0), rot(1, 1)}, torch::kFloat32).view({2, 2});
    const torch::Tensor t = torch::tensor({rot(0, 2), rot(1, 2)}, torch::kFloat32);
    const torch::Tensor proj = torch::matmul(k0, r.t()) + t;
    const torch::Tensor err = (proj - k1.index_select(0, j)).norm(2, 1);
    const double n_mutual = mutual.sum().item<double>();
    const double correct = (mutual & (err < 3)).sum().item<double>();
    EXPECT_GT(n_mutual, 40) << kind;
    EXPECT_GT(correct / n_mutual, 0.7) << kind << ": " << correct << " of " << n_mutual;
  }
}

}  // namespace
}  // namespace mapglue
