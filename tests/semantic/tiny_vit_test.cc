// Parity of MobileSAM's TinyViT encoder and preprocessing with the reference fixture, strict
// loading, keypoint sampling of d_sem and the fusion MLP of Eq. 3.
#include <torch/torch.h>

#include "mapglue/semantic/tiny_vit.h"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <iostream>

#include "mapglue/core/error.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/semantic/fusion.h"
#include "mapglue/semantic/preprocess.h"
#include "mapglue/semantic/semantic.h"
#include "test_util.h"

namespace mapglue {
namespace {

#define REQUIRE_FIXTURE(f) MAPGLUE_REQUIRE_FIXTURE(f, "tinyvit.safetensors")

torch::Tensor Stored(const SafeTensors* f, const std::string& name) { return ToTorch(f->at(name)); }

double MaxAbsDiff(const torch::Tensor& a, const torch::Tensor& b) {
  EXPECT_EQ(a.sizes(), b.sizes());
  if (a.sizes() != b.sizes()) return 1e30;
  return (a.to(torch::kFloat64) - b.to(torch::kFloat64)).abs().max().item<double>();
}

cv::Mat StoredU8(const SafeTensors* f, const std::string& name) {
  const TensorData& t = f->at(name);
  cv::Mat m(static_cast<int>(t.shape[0]), static_cast<int>(t.shape[1]), CV_8UC3);
  std::memcpy(m.data, t.bytes.data(), t.bytes.size());
  return m;
}

// The fixture's encoder with its weights, loaded once.
TinyViT& FixtureNet(const SafeTensors* f) {
  static TinyViT net = [f] {
    TinyViT n;
    LoadStateDict(*n, *f, "image_encoder.", TinyViTUnusedTensors());
    n->eval();
    return n;
  }();
  return net;
}

// A stage output as [H, W, C]: patch_embed is [1, C, H, W], the others tokens [1, H*W, C].
torch::Tensor AsHwc(const torch::Tensor& stage, int64_t side) {
  if (stage.dim() == 4) return stage[0].permute({1, 2, 0});
  return stage[0].reshape({side, side, stage.size(2)});
}

// ---------------------------------------------------------------------------------------------
// Preprocessing

TEST(TinyVitPreprocess, ResizeShapeAsMobileSam) {
  EXPECT_EQ(SamResizeShape({400, 400}), cv::Size(1024, 1024));
  EXPECT_EQ(SamResizeShape({500, 333}), cv::Size(1024, 682));   // 333 * 2.048 = 681.98
  EXPECT_EQ(SamResizeShape({300, 2000}), cv::Size(154, 1024));  // 300 * 0.512 = 153.6
  EXPECT_EQ(SamResizeShape({1024, 1024}), cv::Size(1024, 1024));
}

TEST(TinyVitParity, PilResizeIsBitExact) {
  REQUIRE_FIXTURE(f);
  const cv::Mat rgb = StoredU8(f, "input_rgb_u8");
  const cv::Mat resized = ResizePilBilinear(rgb, SamResizeShape(rgb.size()));
  const cv::Mat expected = StoredU8(f, "input_resized_u8");
  ASSERT_EQ(resized.size(), expected.size());
  cv::Mat diff;
  cv::absdiff(resized.reshape(1), expected.reshape(1), diff);
  double max_diff = 0;
  cv::minMaxLoc(diff, nullptr, &max_diff);
  std::cout << "[ parity ] resize: " << cv::countNonZero(diff) << " values differ, max |diff| " << max_diff << "\n";
  EXPECT_EQ(cv::countNonZero(diff), 0);
}

TEST(TinyVitPreprocess, PilResizeKeepsConstantsAndTracksFloatBilinear) {
  cv::Mat constant(37, 53, CV_8UC3, cv::Scalar(0, 128, 255));
  for (const cv::Size size : {cv::Size(128, 91), cv::Size(20, 11), cv::Size(53, 200)}) {
    const cv::Mat out = ResizePilBilinear(constant, size);
    ASSERT_EQ(out.size(), size);
    EXPECT_EQ(cv::norm(out, cv::Mat(size, CV_8UC3, cv::Scalar(0, 128, 255)), cv::NORM_INF), 0.0);
  }
  // Downsampling by 2.5 along x only: the triangle filter widened to support 2.5 in float, ±1
  // for Pillow's fixed-point rounding.
  cv::Mat ramp(4, 100, CV_8UC1);
  for (int x = 0; x < 100; ++x) ramp.col(x).setTo((x * 37) % 256);
  const cv::Mat out = ResizePilBilinear(ramp, {40, 4});
  for (int xx = 0; xx < 40; ++xx) {
    const double center = (xx + 0.5) * 2.5;
    double sum = 0, weight = 0;
    for (int x = 0; x < 100; ++x) {
      const double w = std::max(0.0, 1.0 - std::abs((x + 0.5 - center) / 2.5));
      sum += w * ramp.at<uchar>(0, x);
      weight += w;
    }
    EXPECT_NEAR(out.at<uchar>(2, xx), sum / weight, 1.0) << "column " << xx;
  }
}

TEST(TinyVitParity, NormalisationIsBitExact) {
  REQUIRE_FIXTURE(f);
  const torch::Tensor x = SamNormalizeAndPad(StoredU8(f, "input_resized_u8"));
  ASSERT_EQ(x.sizes(), (std::vector<int64_t>{1, 3, 1024, 1024}));
  EXPECT_EQ(MaxAbsDiff(x.slice(2, 0, 8), Stored(f, "input_preprocessed_rows0to7")), 0.0);
}

TEST(TinyVitPreprocess, PadsBottomRightWithZeros) {
  cv::Mat rgb(100, 60, CV_8UC3, cv::Scalar(200, 10, 90));
  cv::Size resized;
  const torch::Tensor x = SamPreprocess(rgb, 1024, &resized);
  EXPECT_EQ(resized, cv::Size(614, 1024));
  ASSERT_EQ(x.sizes(), (std::vector<int64_t>{1, 3, 1024, 1024}));
  EXPECT_EQ(x.slice(3, 614).abs().max().item<float>(), 0.0f);
  EXPECT_NEAR(x[0][0][1023][613].item<float>(), (200 - 123.675) / 58.395, 1e-5);
  EXPECT_NEAR(x[0][2][0][0].item<float>(), (90 - 103.53) / 57.375, 1e-5);
}

// ---------------------------------------------------------------------------------------------
// Encoder parity

TEST(TinyVitParity, StagesAndOutput) {
  REQUIRE_FIXTURE(f);
  torch::NoGradGuard no_grad;
  const torch::Tensor x = SamNormalizeAndPad(StoredU8(f, "input_resized_u8"));
  std::vector<torch::Tensor> stages;
  const torch::Tensor out = FixtureNet(f)->forward(x, &stages);
  ASSERT_EQ(stages.size(), 5u);
  const char* names[] = {"patch_embed", "layers.0", "layers.1", "layers.2", "layers.3"};
  const int64_t sides[] = {256, 128, 64, 64, 64};
  for (int i = 0; i < 5; ++i) {
    const torch::Tensor hwc = AsHwc(stages[i], sides[i]);
    const torch::Tensor rows = torch::stack({hwc[0], hwc[sides[i] - 1]});
    const torch::Tensor mean = hwc.to(torch::kFloat64).mean(std::vector<int64_t>{0, 1});
    const std::string m = std::string("intermediate.") + names[i];
    const double rows_diff = MaxAbsDiff(rows, Stored(f, m + ".rows_first_last"));
    const double mean_diff = MaxAbsDiff(mean, Stored(f, m + ".channel_mean"));
    std::cout << "[ parity ] " << names[i] << ": rows_first_last " << rows_diff << ", channel_mean " << mean_diff
              << "\n";
    EXPECT_LT(rows_diff, 2e-4) << names[i];
    EXPECT_LT(mean_diff, 1e-4) << names[i];
  }
  const torch::Tensor expected = Stored(f, "output");
  const double diff = MaxAbsDiff(out, expected);
  std::cout << "[ parity ] output: max |diff| " << diff << " (mean "
            << (out - expected).abs().mean().item<double>() << ")\n";
  EXPECT_LT(diff, 5e-4);
}

TEST(TinyVitParity, ParameterCountAsReference) {
  TinyViT net;
  int64_t params = 0, buffers = 0;
  for (const auto& p : net->parameters()) params += p.numel();
  for (const auto& b : net->buffers()) buffers += b.numel();
  EXPECT_EQ(params, 5743892);  // the reference's 6,065,532 less the unused 321,640 of the head
  EXPECT_EQ(buffers, 9883);
}

// ---------------------------------------------------------------------------------------------
// Strict loading

TEST(TinyVitLoading, StrictAndNamesTheTensor) {
  REQUIRE_FIXTURE(f);
  SafeTensors weights;
  for (const auto& [name, tensor] : f->tensors)
    if (name.rfind("image_encoder.", 0) == 0) weights.tensors[name] = tensor;
  weights.source = "w.safetensors";
  auto expect_error = [](const SafeTensors& file, const std::string& needle) {
    TinyViT net;
    try {
      LoadStateDict(*net, file, "image_encoder.", TinyViTUnusedTensors());
      ADD_FAILURE() << "no error for " << needle;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("w.safetensors"), std::string::npos) << e.what();
    }
  };
  {
    TinyViT net;
    EXPECT_NO_THROW(LoadStateDict(*net, weights, "image_encoder.", TinyViTUnusedTensors()));
  }
  SafeTensors missing = weights;
  missing.tensors.erase("image_encoder.layers.2.blocks.3.attn.attention_biases");
  expect_error(missing, "image_encoder.layers.2.blocks.3.attn.attention_biases");
  SafeTensors missing_stat = weights;
  missing_stat.tensors.erase("image_encoder.layers.0.blocks.1.conv3.bn.running_var");
  expect_error(missing_stat, "image_encoder.layers.0.blocks.1.conv3.bn.running_var");
  SafeTensors extra = weights;
  extra.tensors["image_encoder.layers.3.downsample.conv1.c.weight"] =
      weights.tensors.at("image_encoder.layers.2.downsample.conv1.c.weight");
  expect_error(extra, "image_encoder.layers.3.downsample.conv1.c.weight");
  SafeTensors shape = weights;
  shape.tensors["image_encoder.neck.2.weight"] = TensorData::FromFloat(std::vector<float>(256 * 256), {256, 256, 1, 1});
  expect_error(shape, "image_encoder.neck.2.weight");
  // Without the unused head the file loads as well (a converted checkpoint may drop it).
  SafeTensors headless = weights;
  for (const char* name : {"image_encoder.head.weight", "image_encoder.head.bias", "image_encoder.norm_head.weight",
                           "image_encoder.norm_head.bias"})
    headless.tensors.erase(name);
  TinyViT net;
  EXPECT_NO_THROW(LoadStateDict(*net, headless, "image_encoder.", TinyViTUnusedTensors()));
}

TEST(SemanticEncoder, RefusesMissingWeights) {
  SemanticOptions o;
  try {
    SemanticEncoder encoder(o);
    ADD_FAILURE() << "no error without weights";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("MobileSAM"), std::string::npos) << e.what();
  }
  o.weights = test::TempDir("semantic-absent") + "/mobile_sam_encoder.safetensors";
  try {
    SemanticEncoder encoder(o);
    ADD_FAILURE() << "no error for a missing file";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(o.weights), std::string::npos) << e.what();
  }
}

TEST(SemanticEncoder, EmbedsTheFixtureImageAndSamplesUnitDescriptors) {
  REQUIRE_FIXTURE(f);
  SafeTensors weights;
  for (const auto& [name, tensor] : f->tensors)
    if (name.rfind("image_encoder.", 0) == 0) weights.tensors[name] = tensor;
  SemanticOptions o;
  o.weights = test::TempDir("semantic-weights") + "/encoder.safetensors";
  WriteSafetensors(o.weights, weights);
  SemanticEncoder encoder(o);
  EXPECT_EQ(encoder.weights(), o.weights);

  Features features;
  features.image_size = {400, 400};
  features.keypoints = {{0, 0}, {199.5f, 10.25f}, {399, 399}, {57, 311}};
  const SemanticEmbedding e = encoder.Describe(ImageFromRgb(StoredU8(f, "input_rgb_u8")), &features);
  EXPECT_GT(encoder.last_seconds(), 0.0);
  EXPECT_EQ(e.dense.shape, (std::vector<int64_t>{256, 64, 64}));
  EXPECT_DOUBLE_EQ(e.scale_x, 2.56);
  EXPECT_DOUBLE_EQ(e.scale_y, 2.56);
  const double diff = MaxAbsDiff(ToTorch(e.dense), Stored(f, "output")[0]);
  std::cout << "[ parity ] SemanticEncoder (u8 RGB -> embedding): max |diff| " << diff << "\n";
  EXPECT_LT(diff, 5e-4);
  ASSERT_EQ(features.semantic.rows, 4);
  ASSERT_EQ(features.semantic.cols, 256);
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(cv::norm(features.semantic.row(i)), 1.0, 1e-5);
  // Reuse: sampling the kept embedding again gives the same descriptors.
  EXPECT_EQ(cv::norm(SampleSemantic(e, features.keypoints), features.semantic, cv::NORM_INF), 0.0);
}

// ---------------------------------------------------------------------------------------------
// Sampling d_sem at keypoints

TEST(SemanticSample, GridPointConvention) {
  SemanticEmbedding e;
  e.scale_x = e.scale_y = 1.0;  // a 1024 x 1024 image
  // The centre of cell j is canvas pixel 16 j + 7.5.
  EXPECT_NEAR(SemanticGridPoint(e, {7.5f, 16 * 3 + 7.5f}).x, 0.0, 1e-12);
  EXPECT_NEAR(SemanticGridPoint(e, {7.5f, 16 * 3 + 7.5f}).y, 3.0, 1e-12);
  // The outer edges of the image (-0.5 and W - 0.5) are the outer edges of the grid.
  EXPECT_NEAR(SemanticGridPoint(e, {-0.5f, 1023.5f}).x, -0.5, 1e-12);
  EXPECT_NEAR(SemanticGridPoint(e, {-0.5f, 1023.5f}).y, 63.5, 1e-12);
  e.scale_x = 2.56;
  EXPECT_NEAR(SemanticGridPoint(e, {399.5f, 0}).x, 63.5, 1e-12);
}

TEST(SemanticSample, RecoversALinearEmbedding) {
  // Channel 0 = 1 + column, channel 1 = 1 + row, channel 2 = 1, the rest 0: after L2 normalisation,
  // c0 / c2 and c1 / c2 give back the bilinearly interpolated position exactly.
  const int h = 64, w = 64;
  std::vector<float> values(256 * h * w, 0.0f);
  for (int i = 0; i < h; ++i)
    for (int j = 0; j < w; ++j) {
      values[(0 * h + i) * w + j] = 1.0f + j;
      values[(1 * h + i) * w + j] = 1.0f + i;
      values[(2 * h + i) * w + j] = 1.0f;
    }
  SemanticEmbedding e;
  e.dense = TensorData::FromFloat(values, {256, h, w});
  e.image_size = {500, 333};
  const cv::Size resized = SamResizeShape(e.image_size);
  e.scale_x = static_cast<double>(resized.width) / 500;
  e.scale_y = static_cast<double>(resized.height) / 333;
  const std::vector<cv::Point2f> keypoints = {{10, 10}, {123.25f, 45.5f}, {250, 166.5f}, {489, 320}, {3.9f, 300}};
  const cv::Mat d = SampleSemantic(e, keypoints);
  ASSERT_EQ(d.rows, 5);
  ASSERT_EQ(d.cols, 256);
  for (int k = 0; k < d.rows; ++k) {
    const cv::Point2d g = SemanticGridPoint(e, keypoints[k]);
    ASSERT_GT(g.x, 0.0);  // inside the grid, where bilinear interpolation of a linear map is exact
    EXPECT_NEAR(d.at<float>(k, 0) / d.at<float>(k, 2) - 1.0, (keypoints[k].x + 0.5) * 2.048 / 16 - 0.5, 1e-4);
    EXPECT_NEAR(d.at<float>(k, 1) / d.at<float>(k, 2) - 1.0, g.y, 1e-4);
    EXPECT_NEAR(cv::norm(d.row(k)), 1.0, 1e-5);
  }
  // Outside the cell centres the border value is used (no fading towards zero).
  const cv::Mat corner = SampleSemantic(e, {{0, 0}});
  EXPECT_NEAR(corner.at<float>(0, 0) / corner.at<float>(0, 2), 1.0, 1e-5);
  EXPECT_EQ(SampleSemantic(e, {}).rows, 0);
  EXPECT_THROW(SampleSemantic(SemanticEmbedding{}, keypoints), Error);
}

// ---------------------------------------------------------------------------------------------
// Fusion MLP of Eq. 3

TEST(SemanticFusion, ShapesNamesAndGradients) {
  torch::manual_seed(0);
  SemanticFusion fusion;
  std::vector<std::string> names;
  for (const auto& p : fusion->named_parameters()) names.push_back(p.key());
  EXPECT_EQ(names, (std::vector<std::string>{"0.weight", "0.bias", "1.weight", "1.bias", "3.weight", "3.bias"}));
  EXPECT_EQ(fusion->named_parameters()["0.weight"].sizes(), (std::vector<int64_t>{512, 512}));
  EXPECT_EQ(fusion->named_parameters()["3.weight"].sizes(), (std::vector<int64_t>{256, 512}));

  const torch::Tensor d_str = torch::randn({2, 17, 256}, torch::requires_grad());
  const torch::Tensor d_sem = torch::randn({2, 17, 256}, torch::requires_grad());
  const torch::Tensor d_sal = fusion->forward(d_str, d_sem);
  EXPECT_EQ(d_sal.sizes(), (std::vector<int64_t>{2, 17, 256}));
  EXPECT_TRUE(torch::isfinite(d_sal).all().item<bool>());
  d_sal.pow(2).sum().backward();
  EXPECT_GT(d_str.grad().abs().sum().item<double>(), 0.0);
  EXPECT_GT(d_sem.grad().abs().sum().item<double>(), 0.0);
  for (const auto& p : fusion->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_GT(p.value().grad().abs().sum().item<double>(), 0.0) << p.key();
  }
  // [N, D] descriptors as the extractor gives them, and a wrong width.
  EXPECT_EQ(fusion->forward(torch::randn({5, 256}), torch::randn({5, 256})).sizes(),
            (std::vector<int64_t>{5, 256}));
  EXPECT_THROW(fusion->forward(torch::randn({5, 256}), torch::randn({5, 128})), Error);
  EXPECT_THROW(fusion->forward(torch::randn({5, 256}), torch::randn({4, 256})), Error);
  SemanticFusion narrow(128, 64, 32);
  EXPECT_EQ(narrow->forward(torch::randn({3, 128}), torch::randn({3, 64})).sizes(), (std::vector<int64_t>{3, 32}));
}

}  // namespace
}  // namespace mapglue
