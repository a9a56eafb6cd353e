// Parity of the SuperPoint port with the reference fixture, and properties of SES.
#include <torch/torch.h>

#include "mapglue/features/superpoint.h"

#include <gtest/gtest.h>

#include <iostream>
#include <map>
#include <limits>

#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/features/superpoint_extractor.h"
#include "test_util.h"

namespace mapglue {
namespace {

// The fixture, and a weights-only copy of it (what a user's converted checkpoint looks like).
struct Fixture {
  SafeTensors file;
  std::string weights_path;
};

const Fixture* LoadFixture() {
  static const Fixture* fixture = []() -> const Fixture* {
    const SafeTensors* file = test::SharedFixture("superpoint.safetensors");
    if (!file) return nullptr;
    auto* f = new Fixture;
    f->file = *file;
    SafeTensors weights;
    for (const auto& [name, tensor] : f->file.tensors)
      if (name.rfind("conv", 0) == 0) weights.tensors[name] = tensor;
    f->weights_path = test::TempDir("superpoint-weights") + "/superpoint.safetensors";
    WriteSafetensors(f->weights_path, weights);
    return f;
  }();
  return fixture;
}

#define REQUIRE_FIXTURE(f)          \
  const Fixture* f = LoadFixture(); \
  if (!f) GTEST_SKIP() << test::AbsentFromShared("fixtures/superpoint.safetensors")

torch::Tensor Stored(const Fixture* f, const std::string& name) { return ToTorch(f->file.at(name)); }

double MaxAbsDiff(const torch::Tensor& a, const torch::Tensor& b) {
  EXPECT_EQ(a.sizes(), b.sizes());
  return (a.to(torch::kFloat64) - b.to(torch::kFloat64)).abs().max().item<double>();
}

cv::Mat StoredRgb(const Fixture* f) {
  const TensorData& t = f->file.at("input_rgb_u8");
  cv::Mat rgb(static_cast<int>(t.shape[0]), static_cast<int>(t.shape[1]), CV_8UC3);
  std::memcpy(rgb.data, t.bytes.data(), t.bytes.size());
  return rgb;
}

TEST(SuperPointParity, GrayInputIsBitExact) {
  REQUIRE_FIXTURE(f);
  const torch::Tensor gray = RgbToGray(RgbToTensor(StoredRgb(f)));
  EXPECT_EQ(MaxAbsDiff(gray, Stored(f, "input_gray")), 0.0);
}

TEST(SuperPointParity, DenseHeads) {
  REQUIRE_FIXTURE(f);
  SuperPointNet net;
  LoadStateDict(*net, ReadSafetensors(f->weights_path));
  net->eval();
  torch::NoGradGuard no_grad;
  auto [scores, descriptors] = net->forward(Stored(f, "input_gray"));
  EXPECT_LT(MaxAbsDiff(scores, Stored(f, "dense_scores")), 5e-5);
  EXPECT_LT(MaxAbsDiff(descriptors, Stored(f, "dense_descriptors")), 1e-5);
}

TEST(SuperPointParity, NmsOfStoredScoresIsBitExact) {
  REQUIRE_FIXTURE(f);
  EXPECT_EQ(MaxAbsDiff(SimpleNms(Stored(f, "dense_scores"), 4), Stored(f, "nms_scores")), 0.0);
}

TEST(SuperPointParity, SamplingOfStoredDescriptors) {
  REQUIRE_FIXTURE(f);
  const torch::Tensor sampled = SampleDescriptors(Stored(f, "keypoints")[0], Stored(f, "dense_descriptors"));
  EXPECT_LT(MaxAbsDiff(sampled, Stored(f, "descriptors")[0]), 1e-5);
}

TEST(SuperPointParity, KeypointsScoresAndDescriptorsEndToEnd) {
  REQUIRE_FIXTURE(f);
  SuperPointOptions o;
  o.weights = f->weights_path;
  o.keypoints.ses = false;
  o.max_keypoints = 512;
  SuperPointExtractor extractor(o);
  const Features features = extractor.Extract(ImageFromRgb(StoredRgb(f)));
  ASSERT_EQ(features.size(), 512u);

  // Compare as sets: sort both by (y, x) (the reference's order within near-ties is not robust).
  const torch::Tensor ref_kp = Stored(f, "keypoints")[0], ref_sc = Stored(f, "keypoint_scores")[0],
                      ref_desc = Stored(f, "descriptors")[0];
  const torch::Tensor perm = Stored(f, "perm_raster")[0];
  std::vector<int64_t> order(features.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int64_t a, int64_t b) {
    const auto& p = features.keypoints[a];
    const auto& q = features.keypoints[b];
    return p.y != q.y ? p.y < q.y : p.x < q.x;
  });
  double score_diff = 0, desc_diff = 0;
  for (size_t i = 0; i < order.size(); ++i) {
    const int64_t r = perm[i].item<int64_t>(), k = order[i];
    ASSERT_EQ(features.keypoints[k].x, ref_kp[r][0].item<float>()) << "keypoint " << i;
    ASSERT_EQ(features.keypoints[k].y, ref_kp[r][1].item<float>()) << "keypoint " << i;
    score_diff = std::max(score_diff, std::abs(features.scores[k] - ref_sc[r].item<double>()));
    for (int d = 0; d < 256; ++d)
      desc_diff = std::max(desc_diff, std::abs(features.descriptors.at<float>(static_cast<int>(k), d) -
                                               ref_desc[r][d].item<double>()));
  }
  EXPECT_LT(score_diff, 5e-5);
  EXPECT_LT(desc_diff, 1e-5);
}

// bf16 convolutions (SuperPointOptions::precision, the models' "auto" on CPUs with native bf16)
// against fp32 on the reference image with the reference weights: most keypoints are the same
// pixels, and the descriptors of those agree closely. The numbers are printed for the README.
TEST(SuperPointBf16, KeypointsAndDescriptorsFollowFp32) {
  REQUIRE_FIXTURE(f);
  SuperPointOptions o;
  o.weights = f->weights_path;
  o.max_keypoints = 1024;
  for (const bool ses : {false, true}) {
    o.keypoints.ses = ses;
    o.precision = "fp32";
    SuperPointExtractor fp32(o);
    o.precision = "bf16";
    SuperPointExtractor bf16(o);
    const Image image = ImageFromRgb(StoredRgb(f));
    const Features a = fp32.Extract(image), b = bf16.Extract(image);
    // Scores near the detection threshold may cross it: the counts differ by a few at most.
    EXPECT_NEAR(static_cast<double>(b.size()), static_cast<double>(a.size()), 0.02 * a.size());
    std::map<std::pair<int, int>, int> at;
    for (size_t i = 0; i < b.size(); ++i)
      at[{static_cast<int>(std::lround(b.keypoints[i].x)), static_cast<int>(std::lround(b.keypoints[i].y))}] =
          static_cast<int>(i);
    int same = 0, near = 0;
    double cosine = 0, worst = 1;
    for (size_t i = 0; i < a.size(); ++i) {
      const int x = static_cast<int>(std::lround(a.keypoints[i].x)), y = static_cast<int>(std::lround(a.keypoints[i].y));
      const auto it = at.find({x, y});
      bool found = false;
      for (int dy = -1; dy <= 1 && !found; ++dy)
        for (int dx = -1; dx <= 1 && !found; ++dx) found = at.count({x + dx, y + dy}) > 0;
      near += found;
      if (it == at.end()) continue;
      ++same;
      const double c = a.descriptors.row(static_cast<int>(i)).dot(b.descriptors.row(it->second));
      cosine += c;
      worst = std::min(worst, c);
    }
    const double recall = static_cast<double>(same) / a.size(), recall1 = static_cast<double>(near) / a.size();
    std::cout << "[bf16] " << (ses ? "SES" : "NMS") << ": " << 100 * recall << " % of fp32's keypoints at the same pixel, "
              << 100 * recall1 << " % within 1 px; descriptor cosine mean " << cosine / std::max(same, 1) << ", worst "
              << worst << "\n";
    // Measured here: 93 % (NMS) and 89 % (SES); the rest are swaps at the top-K and threshold boundary.
    EXPECT_GT(recall, 0.85);
    EXPECT_GT(cosine / same, 0.995);
    EXPECT_GT(worst, 0.95);
  }
}

// Mean cosine similarity between the descriptors of distinct cells of a textured image.
double MeanCellSimilarity(SuperPointNetImpl& net) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(5);
  const torch::Tensor image = torch::rand({1, 1, 64, 64});
  const torch::Tensor d = net.forward(image).second.flatten(2)[0];  // [256, 64]
  const torch::Tensor sim = torch::matmul(d.t(), d);
  const int64_t n = sim.size(0);
  return ((sim.sum() - sim.diagonal().sum()) / static_cast<double>(n * (n - 1))).item<double>();
}

TEST(SuperPointInit, FreshNetworkDescriptorsDependOnTheImage) {
  // With torch's default initialisation the biases swamp the signal and all cells get nearly the
  // same descriptor (similarity ~1): the state the first training runs started from.
  torch::manual_seed(0);
  SuperPointNet net;
  const double before = MeanCellSimilarity(*net);
  net->InitForTraining();
  const double after = MeanCellSimilarity(*net);
  EXPECT_GT(before, 0.95);
  EXPECT_LT(after, 0.8) << "default-init similarity " << before;
}

TEST(SuperPointSampling, CellPixelsReadEachCellExactly) {
  // Sampling at CellPixels returns each cell's own (normalised) vector, no blend of neighbours.
  torch::manual_seed(4);
  const int64_t h = 5, w = 7;
  const torch::Tensor dense = torch::randn({1, 16, h, w});
  const torch::Tensor px = CellPixels(h, w);
  ASSERT_EQ(px.sizes(), (torch::IntArrayRef{h * w, 2}));
  EXPECT_NEAR(px[0][0].item<double>(), 3.5, 1e-12);  // the first cell
  EXPECT_NEAR(px[h * w - 1][0].item<double>(), 8 * w - 1, 1e-9);  // the last: 8 w - 1, not 8 (w - 1) + 3.5
  const torch::Tensor sampled = SampleDescriptors(px.to(torch::kFloat32), dense);
  const torch::Tensor cells = torch::nn::functional::normalize(
      dense[0].flatten(1).t(), torch::nn::functional::NormalizeFuncOptions().dim(1));
  EXPECT_LT((sampled - cells).abs().max().item<float>(), 1e-5);
}

TEST(SuperPointLoading, StrictAndNamesTheTensor) {
  REQUIRE_FIXTURE(f);
  const std::string dir = test::TempDir("superpoint-bad");
  SafeTensors weights = ReadSafetensors(f->weights_path);
  auto expect_error = [&](const SafeTensors& file, const std::string& needle) {
    const std::string path = dir + "/w.safetensors";
    WriteSafetensors(path, file);
    SuperPointOptions o;
    o.weights = path;
    try {
      SuperPointExtractor extractor(o);
      ADD_FAILURE() << "no error for " << needle;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("w.safetensors"), std::string::npos) << e.what();
    }
  };
  SafeTensors missing = weights;
  missing.tensors.erase("convPb.bias");
  expect_error(missing, "convPb.bias");
  SafeTensors extra = weights;
  extra.tensors["conv5a.weight"] = weights.tensors.at("convPb.bias");
  expect_error(extra, "conv5a.weight");
  SafeTensors shape = weights;
  shape.tensors["conv1a.weight"] = TensorData::FromFloat(std::vector<float>(64 * 9 * 3), {64, 3, 3, 3});
  expect_error(shape, "conv1a.weight");
  SafeTensors nan = weights;
  std::vector<float> bias(65, 0.1f);
  bias[7] = std::numeric_limits<float>::quiet_NaN();
  nan.tensors["convPb.bias"] = TensorData::FromFloat(bias, {65});
  expect_error(nan, "NaN or infinite");
  bias[7] = std::numeric_limits<float>::infinity();
  nan.tensors["convPb.bias"] = TensorData::FromFloat(bias, {65});
  expect_error(nan, "convPb.bias");
  SuperPointOptions o;
  o.weights = dir + "/absent.safetensors";
  EXPECT_THROW(SuperPointExtractor{o}, Error);
}

TEST(FineHead, ExtractGivesTheHeadsMapAndLeavesTheKeypointsAlone) {
  // A model-file layout (superpoint.*, fine.*): with the head the features carry its full-resolution
  // map (the head's own output on the network's input), and the keypoints, scores and descriptors
  // are those without it; a head with a tensor missing is an error naming it.
  REQUIRE_FIXTURE(f);
  const std::string dir = test::TempDir("superpoint-fine");
  SafeTensors file;
  for (const auto& [name, tensor] : ReadSafetensors(f->weights_path).tensors) file.tensors["superpoint." + name] = tensor;
  torch::manual_seed(3);
  FineNet head;
  head->InitForTraining();
  SaveStateDict(*head, &file, "fine.");
  const std::string path = dir + "/model.safetensors";
  WriteSafetensors(path, file);
  SuperPointOptions o;
  o.weights = path;
  o.prefix = "superpoint.";
  o.max_keypoints = 300;
  const Image image = ImageFromRgb(StoredRgb(f));
  const Features plain = SuperPointExtractor(o).Extract(image);
  EXPECT_TRUE(plain.fine.empty());
  o.fine_prefix = "fine.";
  const Features fine = SuperPointExtractor(o).Extract(image);
  ASSERT_EQ(plain.size(), fine.size());
  for (size_t i = 0; i < plain.size(); ++i) {
    EXPECT_EQ(fine.keypoints[i], plain.keypoints[i]) << i;
    EXPECT_EQ(fine.scores[i], plain.scores[i]);
  }
  EXPECT_EQ(cv::norm(fine.descriptors, plain.descriptors, cv::NORM_INF), 0);
  const int64_t h8 = image.height() / 8 * 8, w8 = image.width() / 8 * 8;
  ASSERT_EQ(fine.fine_size, cv::Size(static_cast<int>(w8), static_cast<int>(h8)));
  ASSERT_EQ(fine.fine.rows, FineNetImpl::kChannels);
  // The same map from the networks run here.
  SuperPointNet net;
  LoadStateDict(*net, file, "superpoint.");
  torch::NoGradGuard no_grad;
  const torch::Tensor gray = RgbToGray(RgbToTensor(image.rgb));
  const torch::Tensor expected = head->forward(net->EncodePyramid(gray))[0].reshape({FineNetImpl::kChannels, -1});
  EXPECT_LT((MatToTensor(fine.fine) - expected).abs().max().item<float>(), 1e-4);
  EXPECT_EQ(fine.fine_temperature, FineNetImpl::kTemperature);
  // fine_centred runs the same weights as a centred head; fine_temperature goes to the features.
  o.fine_centred = true;
  o.fine_temperature = 0.03;
  FineNet centred(true);
  LoadStateDict(*centred, file, "fine.");
  const torch::Tensor expected_centred =
      centred->forward(net->EncodePyramid(gray))[0].reshape({FineNetImpl::kChannels, -1});
  const Features fine_centred = SuperPointExtractor(o).Extract(image);
  EXPECT_LT((MatToTensor(fine_centred.fine) - expected_centred).abs().max().item<float>(), 1e-4);
  EXPECT_EQ(fine_centred.fine_temperature, 0.03);
  EXPECT_GT((expected_centred - expected).abs().max().item<float>(), 1e-2);
  file.tensors.erase("fine.convFa.bias");
  WriteSafetensors(path, file);
  try {
    SuperPointExtractor broken(o);
    ADD_FAILURE() << "no error for a head without fine.convFa.bias";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("fine.convFa.bias"), std::string::npos) << e.what();
  }
}

// ---------------------------------------------------------------------------------------------
// SES properties

TEST(Ses, RadiusMapSpansItsLimits) {
  const torch::Tensor ramp = torch::linspace(0, 1, 64).view({1, 64}).expand({64, 64}).contiguous();
  const torch::Tensor image = ramp * ramp * 0.5f;  // gradient grows along x
  const torch::Tensor g = SaliencyMap(image, 4.0);
  EXPECT_NEAR(g.min().item<double>(), 0.0, 1e-6);
  EXPECT_NEAR(g.max().item<double>(), 1.0, 1e-6);
  const torch::Tensor r = RadiusMap(g, 1, 7);
  EXPECT_NEAR(r.min().item<double>(), 1.0, 1e-5);
  EXPECT_NEAR(r.max().item<double>(), 7.0, 1e-5);
  // Eq. 1 by hand at one pixel: ((G - Gmin) / (Gmax - Gmin + eps))^4 with the Sobel magnitude G.
  const torch::Tensor g1 = SaliencyMap(image, 1.0);
  EXPECT_NEAR(g.index({10, 30}).item<double>(), std::pow(g1.index({10, 30}).item<double>(), 4), 1e-6);
}

TEST(Ses, EveryKeptPointIsTheMaximumOfItsOwnWindow) {
  torch::manual_seed(3);
  const int h = 48, w = 56;
  const torch::Tensor scores = torch::rand({h, w});
  const torch::Tensor radius = torch::rand({h, w}) * 6 + 1;
  const torch::Tensor kept = AdaptiveNms(scores, radius);
  const auto s = scores.accessor<float, 2>();
  const auto r = radius.accessor<float, 2>();
  const auto k = kept.accessor<float, 2>();
  int survivors = 0;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const int rr = static_cast<int>(std::lround(r[y][x]));
      bool is_max = true;
      for (int dy = -rr; dy <= rr && is_max; ++dy)
        for (int dx = -rr; dx <= rr; ++dx) {
          const int yy = y + dy, xx = x + dx;
          if (yy >= 0 && yy < h && xx >= 0 && xx < w && s[yy][xx] > s[y][x]) {
            is_max = false;
            break;
          }
        }
      EXPECT_EQ(k[y][x] > 0, is_max) << "(" << x << ", " << y << ")";
      if (is_max) {
        EXPECT_EQ(k[y][x], s[y][x]);
      }
      survivors += is_max;
    }
  }
  EXPECT_GT(survivors, 10);
}

TEST(Ses, SelectionTakesTopKAndReturnsWhatThereIs) {
  torch::Tensor scores = torch::zeros({32, 32});
  scores.index_put_({10, 12}, 0.9);
  scores.index_put_({20, 5}, 0.5);
  scores.index_put_({2, 2}, 0.99);   // inside the 4 px border
  scores.index_put_({15, 15}, 1e-4); // below the threshold
  auto [kp, sc] = SelectKeypoints(scores, 0.0005, 4, 2048);
  ASSERT_EQ(kp.size(0), 2);
  EXPECT_EQ(kp[0][0].item<float>(), 12);
  EXPECT_EQ(kp[0][1].item<float>(), 10);
  EXPECT_FLOAT_EQ(sc[1].item<float>(), 0.5f);
  auto [kp1, sc1] = SelectKeypoints(scores, 0.0005, 4, 1);
  EXPECT_EQ(kp1.size(0), 1);
}

// Half weak texture, half strong structure (black and white bars of varying width: the strongest
// gradients of the image): SES keeps clearly more of its keypoints on the structured half than
// SuperPoint's fixed NMS does with the same network. (With alpha = 4 only gradients near the image's
// maximum get small radii, so the structure must be the strongest edge content of the image.)
TEST(Ses, KeypointsConcentrateWhereTheImageIsTextured) {
  REQUIRE_FIXTURE(f);
  cv::Mat gray(256, 256, CV_8U);
  cv::RNG rng(5);
  rng.fill(gray, cv::RNG::NORMAL, 128, 2);  // nearly flat
  for (int x = 128, bar = 0; x < 256; ++bar) {
    const int width = rng.uniform(4, 14);
    gray.colRange(x, std::min(256, x + width)).setTo(bar % 2 ? 255 : 0);
    x += width;
  }
  cv::Mat rgb;
  cv::cvtColor(gray, rgb, cv::COLOR_GRAY2RGB);
  const Image image = ImageFromRgb(rgb);
  auto textured_fraction = [&](bool ses) {
    SuperPointOptions o;
    o.weights = f->weights_path;
    o.keypoints.ses = ses;
    o.max_keypoints = 8192;  // no top-K cut: compare what the two NMS keep
    SuperPointExtractor extractor(o);
    const Features a = extractor.Extract(image), b = extractor.Extract(image);
    EXPECT_EQ(a.keypoints, b.keypoints) << "not deterministic";
    int right_half = 0;
    for (const auto& p : a.keypoints) right_half += p.x >= 128;
    return static_cast<double>(right_half) / std::max<size_t>(1, a.size());
  };
  const double ses = textured_fraction(true), plain = textured_fraction(false);
  std::cout << "  keypoints on the textured half: SES " << ses << ", SuperPoint NMS " << plain << "\n";
  EXPECT_GT(ses, 0.7);  // measured 0.78 (SuperPoint NMS: 0.50)
  EXPECT_GT(ses, plain + 0.2);
}

TEST(Ses, KeypointsAreInInputPixelsWhenTheNetworkRunsResized) {
  REQUIRE_FIXTURE(f);
  SuperPointOptions o;
  o.weights = f->weights_path;
  o.max_keypoints = 300;
  cv::Mat big;
  cv::resize(StoredRgb(f), big, cv::Size(800, 800), 0, 0, cv::INTER_LINEAR);
  SuperPointExtractor full(o);
  o.max_side = 400;
  SuperPointExtractor resized(o);
  const Features a = resized.Extract(ImageFromRgb(big));
  EXPECT_EQ(a.image_size, cv::Size(800, 800));
  float max_x = 0;
  for (const auto& p : a.keypoints) max_x = std::max(max_x, p.x);
  EXPECT_GT(max_x, 700.f);  // spread over the 800 px input, not the 400 px network input
  // Every keypoint of the resized run is at 2x + 0.5 of a network pixel.
  for (const auto& p : a.keypoints) EXPECT_NEAR(std::fmod(p.x - 0.5f, 2.0f), 0.0f, 1e-4f);
}

}  // namespace
}  // namespace mapglue
