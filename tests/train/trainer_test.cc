#include "mapglue/train/trainer.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/safetensors.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/io/image.h"
#include "mapglue/pipeline/model.h"
#include "mapglue/train/alike.h"
#include "mapglue/train/data.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace mapglue {
namespace {

// Four aligned synthetic map/aerial pairs in folders map/ and aerial/.
std::string SyntheticSet() {
  const std::string dir = test::TempDir("train_synthetic");
  if (!fs::exists(fs::path(dir) / "aerial" / "s13.png")) WriteSceneSet(dir, 4, 10, cv::Size(160, 128));
  return dir;
}

TrainConfig TinyConfig() {
  const std::string dir = SyntheticSet();
  TrainConfig c = TrainConfig::FromJson(nlohmann::json::object());
  c.data.sources = {{"aligned:" + dir + "/map," + dir + "/aerial", 1, "1-4"}};
  c.data.size = 96;
  c.data.workers = 1;
  c.data.max_translation = 0.1;
  c.data.min_scale = 0.9, c.data.max_scale = 1.1;
  c.model.matcher.n_layers = 2;
  c.model.matcher.descriptor_dim = 64;
  c.keypoints = 96;
  c.optimizer.batch_size = 2;
  c.optimizer.micro_batch = 1;
  c.init.freeze_conv1 = true;
  c.optimizer.lr = 1e-3;
  c.validation.every = 0;
  c.checkpoint_every = 1000;
  return c;
}

TEST(TrainData, DeterministicAndConsistentGroundTruth) {
  const TrainConfig c = TinyConfig();
  TrainData data(c.data, 7);
  const TrainSample a = data.MakeSample(3, 1), b = data.MakeSample(3, 1);
  ASSERT_EQ(a.image0.size(), cv::Size(96, 96));
  EXPECT_EQ(cv::norm(a.image0, b.image0, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(a.image1, b.image1, cv::NORM_INF), 0);
  const TrainSample other = data.MakeSample(4, 1);
  EXPECT_GT(cv::norm(a.image1, other.image1, cv::NORM_L1), 0);
  // The queue yields the same batches as MakeBatch, in order.
  BatchQueue queue(data, 2, 5);
  const TrainBatch q5 = queue.Next(), q6 = queue.Next();
  EXPECT_EQ(cv::norm(q6[1].image0, data.MakeSample(6, 1).image0, cv::NORM_INF), 0);
  EXPECT_EQ(q5.size(), 2u);
}

TEST(TrainData, GroundTruthMapsView0OntoView1) {
  // The same image on both sides, no photometric change: warping view 0 by the ground truth must
  // reproduce view 1 where they overlap.
  const std::string dir = SyntheticSet();
  DataOptions o = TinyConfig().data;
  o.sources = {{"aligned:" + dir + "/aerial," + dir + "/aerial", 1, "1-4"}};
  o.brightness = o.contrast = o.gamma = o.noise = o.blur_probability = 0;
  o.max_translation = 0.2, o.min_scale = 0.7, o.max_scale = 1.3;
  TrainData data(o, 3);
  for (int i = 0; i < 4; ++i) {
    const TrainSample s = data.MakeSample(i, 0);
    cv::Mat warped, mask;
    cv::warpPerspective(s.image0, warped, cv::Mat(s.H_1_from_0), s.image1.size());
    cv::warpPerspective(cv::Mat::ones(s.image0.size(), CV_8U), mask, cv::Mat(s.H_1_from_0), s.image1.size(),
                        cv::INTER_NEAREST);
    cv::erode(mask, mask, cv::Mat::ones(7, 7, CV_8U));
    ASSERT_GT(cv::countNonZero(mask), 500) << i;
    const double err = cv::mean(cv::abs(warped - s.image1), mask)[0];
    EXPECT_LT(err, 0.05) << "sample " << i;
  }
}

TEST(Trainer, FewStepsLowerTheLoss) {
  // Unimodal pairs under mild transforms: the loss on a fixed batch drops within a few steps.
  const std::string dir = test::TempDir("train_lower");
  fs::remove_all(dir);
  TrainConfig c = TinyConfig();
  const std::string data = SyntheticSet();
  c.data.sources = {{"aligned:" + data + "/aerial," + data + "/aerial", 1, "1-4"}};
  c.data.max_rotation_deg = 10, c.data.perspective = 0.02;
  Trainer trainer(c, dir, false);
  const double before = trainer.LossOn(0);
  for (int i = 0; i < 8; ++i) trainer.Step();
  const double after = trainer.LossOn(0);
  EXPECT_LT(after, before);
  EXPECT_TRUE(fs::exists(fs::path(dir) / "log.csv"));
}

TEST(Trainer, ResumeContinuesExactlyAndExportLoads) {
  const std::string a = test::TempDir("train_resume_a"), b = test::TempDir("train_resume_b");
  fs::remove_all(a), fs::remove_all(b);
  TrainConfig c = TinyConfig();
  double third = 0;
  {
    Trainer t(c, a, false);
    t.Step(), t.Step();
    third = t.Step().loss;
  }
  {
    Trainer t(c, b, false);
    t.Step(), t.Step();
    t.SaveCheckpoint();
  }
  Trainer resumed(c, b, true);
  EXPECT_EQ(resumed.step(), 2);
  EXPECT_NEAR(resumed.Step().loss, third, 1e-4 * std::max(1.0, std::abs(third)));
  // The exported model loads as a learned method.
  const std::string model = (fs::path(b) / "export.safetensors").string();
  ExportCheckpoint(b, model);
  MethodOptions mo;
  mo.weights = model;
  mo.max_keypoints = 64;
  EXPECT_NO_THROW(MakeLearnedMethod("fastmapglue", mo));
}

TEST(Trainer, DivergenceAndBadRunFoldersAreClearErrors) {
  // lr 1e308: the first update sends weights to the limits of float; the run ends with a message
  // naming the step, and the checkpoint (of step 0 here: none was written) is not overwritten.
  TrainConfig c = TinyConfig();
  c.optimizer.lr = 1e308;
  const std::string dir = test::TempDir("train_diverge");
  fs::remove_all(dir);
  {
    Trainer trainer(c, dir, false);
    try {
      for (int i = 0; i < 4; ++i) trainer.Step();
      ADD_FAILURE() << "no divergence reported";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("training diverged at step "), std::string::npos) << e.what();
    }
  }
  // A truncated checkpoint is named as such.
  const std::string run = test::TempDir("train_truncated");
  fs::remove_all(run);
  {
    Trainer trainer(TinyConfig(), run, false);
    trainer.Step();
    trainer.SaveCheckpoint();
  }
  const std::string checkpoint = run + "/checkpoint.pt";
  fs::resize_file(checkpoint, fs::file_size(checkpoint) / 2);
  try {
    Trainer resumed(TinyConfig(), run, true);
    ADD_FAILURE() << "a truncated checkpoint was resumed";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(checkpoint + ": truncated or corrupt checkpoint"), std::string::npos)
        << e.what();
  }
  EXPECT_THROW(ExportCheckpoint(run, run + "/m.safetensors"), Error);
  // A file where the run folder should be.
  const std::string file = test::TempDir("train_file") + "/not-a-folder";
  std::ofstream(file) << "x";
  EXPECT_THROW(Trainer(TinyConfig(), file, false), Error);
}

// The tensors of a run's current weights, by name (F32).
std::map<std::string, torch::Tensor> RunWeights(Trainer& trainer, const std::string& dir) {
  trainer.SaveCheckpoint();
  const std::string path = dir + "/weights.safetensors";
  ExportCheckpoint(dir, path, false);
  std::map<std::string, torch::Tensor> out;
  for (const auto& [name, t] : ReadSafetensors(path).tensors) out[name] = ToTorch(t).clone();
  return out;
}

// Whether any tensor whose name starts with `prefix` differs between the two.
bool Changed(const std::map<std::string, torch::Tensor>& a, const std::map<std::string, torch::Tensor>& b,
             const std::string& prefix) {
  bool any = false, seen = false;
  for (const auto& [name, t] : a) {
    if (name.rfind(prefix, 0) != 0) continue;
    seen = true;
    any = any || !torch::equal(t, b.at(name));
  }
  EXPECT_TRUE(seen) << prefix;
  return any;
}

TEST(Trainer, LossWeightsDecideWhichNetworkLearns) {
  TrainConfig c = TinyConfig();
  c.init.freeze_conv1 = false;
  {
    // Backbone-only stage: the matcher is not run and keeps its weights.
    const std::string dir = test::TempDir("train_backbone_only");
    fs::remove_all(dir);
    c.loss.matcher = 0;
    Trainer trainer(c, dir, false);
    const auto before = RunWeights(trainer, dir);
    const StepStats s = trainer.Step();
    const auto after = RunWeights(trainer, dir);
    EXPECT_FALSE(Changed(before, after, "matcher."));
    EXPECT_TRUE(Changed(before, after, "superpoint."));
    EXPECT_GT(s.descriptor, 0);
    EXPECT_GT(s.positives, 0);
  }
  {
    // Only the matcher's loss, with detached descriptors: SuperPoint keeps its weights.
    const std::string dir = test::TempDir("train_matcher_only");
    fs::remove_all(dir);
    c.loss.matcher = 1, c.loss.matcher_trains_backbone = false, c.loss.descriptor = 0, c.loss.detector = 0;
    Trainer trainer(c, dir, false);
    const auto before = RunWeights(trainer, dir);
    trainer.Step();
    const auto after = RunWeights(trainer, dir);
    EXPECT_TRUE(Changed(before, after, "matcher."));
    EXPECT_FALSE(Changed(before, after, "superpoint."));
  }
  c.loss.matcher = c.loss.descriptor = c.loss.detector = 0;
  EXPECT_THROW(c.Check(), Error);
}

TEST(Trainer, InitWeightsStartsTheNetworksOfAnotherRun) {
  TrainConfig c = TinyConfig();
  const std::string a = test::TempDir("train_init_a"), b = test::TempDir("train_init_b");
  fs::remove_all(a), fs::remove_all(b);
  std::map<std::string, torch::Tensor> first;
  {
    Trainer t(c, a, false);
    t.Step();
    first = RunWeights(t, a);
  }
  c.init.weights = a + "/weights.safetensors";
  c.seed = 5;  // another seed: nothing but the file can make the SuperPoints equal
  Trainer t(c, b, false);
  const auto second = RunWeights(t, b);
  EXPECT_FALSE(Changed(first, second, "superpoint."));
  EXPECT_FALSE(Changed(first, second, "matcher."));  // a model file's matcher carries on too
  // init_matcher false: only SuperPoint; the matcher starts as matcher_init says.
  c.init.matcher = false;
  const std::string d = test::TempDir("train_init_d");
  fs::remove_all(d);
  Trainer u(c, d, false);
  const auto third = RunWeights(u, d);
  EXPECT_FALSE(Changed(first, third, "superpoint."));
  EXPECT_TRUE(Changed(first, third, "matcher."));
  c.init.matcher = true;
  c.init.weights = b + "/missing.safetensors";
  EXPECT_THROW(c.Check(), Error);
  c.init.weights = "", c.init.matcher_init = "zeros";
  EXPECT_THROW(c.Check(), Error);
}

TEST(Trainer, TrainableLimitsWhatLearns) {
  // The detector head alone: a step moves convPa/convPb and nothing else; a prefix that names
  // no parameter is an error.
  TrainConfig c = TinyConfig();
  c.loss.matcher = 0;
  c.init.trainable = {"superpoint.convPa", "superpoint.convPb"};
  const std::string dir = test::TempDir("train_trainable");
  fs::remove_all(dir);
  Trainer t(c, dir, false);
  const auto before = RunWeights(t, dir);
  t.Step();
  const auto after = RunWeights(t, dir);
  EXPECT_TRUE(Changed(before, after, "superpoint.convPa"));
  EXPECT_TRUE(Changed(before, after, "superpoint.convPb"));
  EXPECT_FALSE(Changed(before, after, "superpoint.conv1"));
  EXPECT_FALSE(Changed(before, after, "superpoint.convD"));
  EXPECT_FALSE(Changed(before, after, "matcher."));
  c.init.trainable = {"superpoint.convX"};
  const std::string bad = test::TempDir("train_trainable_bad");
  fs::remove_all(bad);
  EXPECT_THROW(Trainer(c, bad, false), Error);
}

TEST(Trainer, ConfidenceStageTrainsTheConfidenceHeadsAlone) {
  // The heads-only stage of the adaptive matcher: matcher 0 and confidence 1 still run the
  // matcher; only token_confidence learns, its loss falls on a fixed batch, and log.csv gains
  // the column. Confidence without deep supervision is refused.
  TrainConfig c = TinyConfig();
  c.model.matcher.n_layers = 3;
  c.loss.matcher = 0, c.loss.descriptor = 0, c.loss.detector = 0;
  c.loss.confidence = 1;
  c.optimizer.lr = 1e-2;
  c.init.trainable = {"matcher.token_confidence"};
  const std::string dir = test::TempDir("train_confidence");
  fs::remove_all(dir);
  Trainer t(c, dir, false);
  const double start = t.LossOn(0);
  const auto before = RunWeights(t, dir);
  for (int i = 0; i < 12; ++i) t.Step();
  const auto after = RunWeights(t, dir);
  EXPECT_TRUE(Changed(before, after, "matcher.token_confidence"));
  EXPECT_FALSE(Changed(before, after, "matcher.transformers"));
  EXPECT_FALSE(Changed(before, after, "superpoint."));
  EXPECT_LT(t.LossOn(0), 0.9 * start);
  std::ifstream log(fs::path(dir) / "log.csv");
  std::string header;
  std::getline(log, header);
  EXPECT_NE(header.find(",confidence"), std::string::npos) << header;
  c.loss.deep_supervision = false;
  EXPECT_THROW(c.Check(), Error);
}

TEST(Trainer, TheMatcherSeesOnlyRealKeypointsWhateverTheCap) {
  // 96 px views hold at most 144 keypoints (one per 8 x 8 cell): caps of 200 and 800 select the
  // same keypoints, and the views of a micro-batch, padded to the most of them with the rest
  // masked, give the same loss (the matcher's work follows the real counts, not the cap).
  TrainConfig c = TinyConfig();
  c.optimizer.micro_batch = 2;
  double loss[2] = {0, 0};
  for (int k = 0; k < 2; ++k) {
    c.keypoints = k == 0 ? 200 : 800;
    const std::string dir = test::TempDir("train_cap" + std::to_string(k));
    fs::remove_all(dir);
    Trainer t(c, dir, false);
    loss[k] = t.LossOn(0);
  }
  EXPECT_GT(loss[0], 0);
  EXPECT_NEAR(loss[1], loss[0], 1e-5 * std::abs(loss[0]));
}

TEST(Trainer, Bf16ConvolutionsGiveTheFp32LossWithinRounding) {
  // The same weights (seed) and batch: SuperPoint's convolutions in bfloat16 (8 mantissa bits)
  // change the loss by rounding only, and a bad precision is a clear error.
  TrainConfig c = TinyConfig();
  const std::string a = test::TempDir("train_fp32"), b = test::TempDir("train_bf16");
  fs::remove_all(a), fs::remove_all(b);
  double fp32 = 0, bf16 = 0;
  {
    Trainer t(c, a, false);
    fp32 = t.LossOn(0);
  }
  c.precision = "bf16";
  {
    Trainer t(c, b, false);
    bf16 = t.LossOn(0);
    EXPECT_TRUE(std::isfinite(t.Step().loss));
  }
  EXPECT_NE(fp32, bf16);
  EXPECT_NEAR(bf16, fp32, 0.05 * std::abs(fp32));
  c.precision = "fp16";
  EXPECT_THROW(c.Check(), Error);
}

// A teacher file: the ALIKE tensors of `kind`, randomly initialised (a random network still has a
// similarity structure to distil) unless the published weights are beside the checkout.
std::string TeacherFile(const std::string& kind, bool* published) {
  const std::string shared = test::SharedDir(), real = shared + "/weights/alike/" + kind + ".pth";
  *published = !shared.empty() && fs::exists(real);
  if (*published) return real;
  const std::string path = test::TempDir("train_teacher") + "/" + kind + ".safetensors";
  torch::manual_seed(9);
  ALNet net(AlikeConfig::Named(kind));
  SafeTensors file;
  SaveStateDict(*net, &file);
  WriteSafetensors(path, file);
  return path;
}

// A backbone-only configuration whose only losses are the teacher's (the published ALIKE-t when
// it is beside the checkout, else a random one at a threshold its scores reach).
TrainConfig TeacherOnlyConfig(bool* published) {
  TrainConfig c = TinyConfig();
  c.teacher.weights = TeacherFile("alike-t", published);
  c.loss.matcher = c.loss.descriptor = c.loss.detector = 0;
  c.teacher.threshold = *published ? 0.2 : 0.45;  // a random teacher's scores sit near 0.5
  return c;
}

TEST(Trainer, DistillationStepsLowerTheDistillationLoss) {
  // A backbone-only stage with nothing but the two distillation losses: their sum on a fixed batch
  // drops within a few steps.
  bool published = false;
  const TrainConfig c = TeacherOnlyConfig(&published);
  const std::string dir = test::TempDir("train_distil");
  fs::remove_all(dir);
  Trainer trainer(c, dir, false);
  const double before = trainer.LossOn(0);
  StepStats s;
  for (int i = 0; i < 8; ++i) s = trainer.Step();
  const double after = trainer.LossOn(0);
  EXPECT_LT(after, before) << (published ? "published" : "random") << " teacher";
  EXPECT_GT(s.teacher_descriptor, 0);
  EXPECT_GT(s.teacher_detector, 0);
  std::ifstream log(fs::path(dir) / "log.csv");
  std::string header;
  std::getline(log, header);
  EXPECT_NE(header.find(",teacher_descriptor,teacher_detector"), std::string::npos) << header;
  // The teacher keys round-trip and are checked.
  EXPECT_EQ(TrainConfig::FromJson(c.ToJson()).teacher.weights, c.teacher.weights);
  EXPECT_THROW(TrainConfig::FromJson(nlohmann::json{{"teacher", dir + "/absent.pth"}}), Error);
  EXPECT_THROW(TrainConfig::FromJson(nlohmann::json{{"teacher", c.teacher.weights}, {"teacher_kind", "alike-x"}}),
               Error);
  // Without a teacher the log keeps its columns.
  const std::string plain = test::TempDir("train_plain_log");
  fs::remove_all(plain);
  {
    Trainer t(TinyConfig(), plain, false);
    t.Step();
  }
  std::ifstream plain_log(fs::path(plain) / "log.csv");
  std::getline(plain_log, header);
  EXPECT_EQ(header.find("teacher"), std::string::npos) << header;
}

TEST(Trainer, CrossViewDetectorDistillationLearnsAndChecksItsKeys) {
  // The detector distillation on keypoints that repeat across the pair: it lowers its own loss on a
  // fixed batch, and its keys round-trip and are checked.
  bool published = false;
  TrainConfig c = TeacherOnlyConfig(&published);
  c.teacher.descriptor_weight = 0;
  c.teacher.cross_view = true;
  const std::string dir = test::TempDir("train_cross_view");
  fs::remove_all(dir);
  Trainer trainer(c, dir, false);
  const double before = trainer.LossOn(0);
  StepStats s;
  for (int i = 0; i < 8; ++i) s = trainer.Step();
  EXPECT_LT(trainer.LossOn(0), before) << (published ? "published" : "random") << " teacher";
  EXPECT_GT(s.teacher_detector, 0);
  // Positions only (the loss over the labelled cells' 64 pixels; loss_test.cc has its known
  // answer): the same network on the same batch has another loss, and the run steps.
  c.teacher.positions_only = true;
  const std::string dir2 = test::TempDir("train_cross_view_positions");
  fs::remove_all(dir2);
  Trainer positions(c, dir2, false);
  EXPECT_GT(std::abs(positions.LossOn(0) - before), 1e-3);
  s = positions.Step();
  EXPECT_GT(s.teacher_detector, 0);
  const TrainConfig back = TrainConfig::FromJson(c.ToJson());
  EXPECT_TRUE(back.teacher.positions_only);
  EXPECT_TRUE(back.teacher.cross_view);
  EXPECT_EQ(back.teacher.cross_view_px, c.teacher.cross_view_px);
  EXPECT_THROW(TrainConfig::FromJson(nlohmann::json{{"teacher", c.teacher.weights}, {"teacher_cross_view_px", -1}}),
               Error);
}

TEST(Trainer, RepeatabilityLossTrainsTheDetectorAndIsLogged) {
  // A detector-only stage on the repeatability loss alone: it lowers that loss on a fixed batch and
  // has its column in log.csv.
  TrainConfig c = TinyConfig();
  c.loss.matcher = c.loss.descriptor = c.loss.detector = 0;
  c.loss.repeatability = 1;
  c.loss.repeatability_patch = 8;
  c.init.trainable = {"superpoint.convPa", "superpoint.convPb"};
  const std::string dir = test::TempDir("train_repeatability");
  fs::remove_all(dir);
  Trainer trainer(c, dir, false);
  const double before = trainer.LossOn(0);
  StepStats s;
  for (int i = 0; i < 8; ++i) s = trainer.Step();
  EXPECT_LT(trainer.LossOn(0), before);
  EXPECT_GT(s.repeatability, 0);
  std::ifstream log(fs::path(dir) / "log.csv");
  std::string header;
  std::getline(log, header);
  EXPECT_NE(header.find(",repeatability"), std::string::npos) << header;
  EXPECT_EQ(TrainConfig::FromJson(c.ToJson()).loss.repeatability_patch, 8);
  EXPECT_THROW(TrainConfig::FromJson(nlohmann::json{{"repeatability_patch", 7}}), Error);
}

TEST(Trainer, FineLossTrainsTheFineHeadAloneAndItsModelCarriesIt) {
  // The fine head alone on its loss: it lowers the loss on a fixed batch, nothing else moves, the
  // log has its columns, and the exported model gives fine maps unless told not to.
  TrainConfig c = TinyConfig();
  c.loss.matcher = c.loss.descriptor = c.loss.detector = 0;
  c.loss.fine = 1;
  c.init.trainable = {"fine."};
  const std::string dir = test::TempDir("train_fine");
  fs::remove_all(dir);
  Trainer trainer(c, dir, false);
  const auto before = RunWeights(trainer, dir);
  const double loss_before = trainer.LossOn(0);
  StepStats s;
  for (int i = 0; i < 10; ++i) s = trainer.Step();
  EXPECT_LT(trainer.LossOn(0), loss_before);
  EXPECT_GT(s.fine_px, 0);
  const auto after = RunWeights(trainer, dir);
  EXPECT_TRUE(Changed(before, after, "fine."));
  EXPECT_FALSE(Changed(before, after, "superpoint."));
  EXPECT_FALSE(Changed(before, after, "matcher."));
  std::ifstream log(fs::path(dir) / "log.csv");
  std::string header;
  std::getline(log, header);
  EXPECT_NE(header.find(",fine,fine_px"), std::string::npos) << header;

  const cv::Mat aerial = LoadImage(SyntheticSet() + "/aerial/s10.png").rgb;
  for (const bool on : {true, false}) {
    MethodOptions mo;
    mo.weights = dir + "/weights.safetensors";
    mo.fine_matching = on;
    const Features f = MakeLearnedMethod(c.model.name, mo)->extractor().Extract(ImageFromRgb(aerial));
    EXPECT_EQ(f.fine.empty(), !on);
  }

  // Without the fine loss (and no head in init_weights) a run neither trains nor exports one.
  TrainConfig plain = TinyConfig();
  const std::string plain_dir = test::TempDir("train_fine_plain");
  fs::remove_all(plain_dir);
  Trainer without(plain, plain_dir, false);
  for (const auto& [name, t] : RunWeights(without, plain_dir)) EXPECT_NE(name.rfind("fine.", 0), 0u) << name;
  EXPECT_THROW(TrainConfig::FromJson(nlohmann::json{{"fine_weight", -1}}), Error);
}

TEST(TrainData, ViewScaleOneCropsAtTheNativeResolution) {
  // view_scale 1: view 1 is a window of the source image at its own scale (the 160 x 128 synthetic
  // images are cropped to 96 x 96, not resized), so it is found in the source with correlation ~1.
  const std::string dir = SyntheticSet();
  DataOptions o = TinyConfig().data;
  o.sources = {{"aligned:" + dir + "/aerial," + dir + "/aerial", 1, "1-4"}};
  o.brightness = o.contrast = o.gamma = o.noise = o.blur_probability = 0;
  o.swap_probability = 0;
  o.view_scale = 1;
  TrainData data(o, 11);
  for (int i = 0; i < 3; ++i) {
    const TrainSample s = data.MakeSample(i, 0);
    cv::Mat full = LoadImage(dir + "/aerial/" + s.name).Gray(), f, result;
    full.convertTo(f, CV_32F, 1.0 / 255);
    cv::matchTemplate(f, s.image1, result, cv::TM_CCOEFF_NORMED);
    double best = 0;
    cv::minMaxLoc(result, nullptr, &best);
    EXPECT_GT(best, 0.99) << s.name;
  }
}

}  // namespace
}  // namespace mapglue
