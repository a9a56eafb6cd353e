#include "mapglue/train/trainer.h"

#include <ATen/autocast_mode.h>
#include <torch/torch.h>

#include <algorithm>
#include <atomic>
#include <cinttypes>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/progress.h"
#include "mapglue/core/timer.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/eval/benchmark.h"
#include "mapglue/features/superpoint.h"
#include "mapglue/matcher/learned_matcher.h"
#include "mapglue/matcher/mapglue_net.h"
#include "mapglue/train/alike.h"
#include "mapglue/train/ground_truth.h"
#include "mapglue/train/loss.h"

namespace fs = std::filesystem;
namespace F = torch::nn::functional;

namespace mapglue {

namespace {

std::vector<DataSource> DefaultSources() {
  const std::string d = "../shared/data/";
  return {{"srif:" + d + "srif/Optical-Map", 4, ""},
          {"srif:" + d + "srif/Optical-Optical", 1, ""},
          {"srif:" + d + "srif/Optical-Infrared", 1, ""},
          {"srif:" + d + "srif/Optical-Depth", 1, ""},
          {"srif:" + d + "srif/Nighttime", 1, ""},
          {"nirvis:" + d + "nir-vis-rs", 1, ""},
          {"suffix:" + d + "3mos,_optical,_sar", 1, ""},
          {"aligned:" + d + "roadscene/visible," + d + "roadscene/infrared", 0.5, ""}};
}

TrainConfig Defaults() {
  TrainConfig c;
  c.model = ModelConfig::Named("fastmapglue");
  c.data.sources = DefaultSources();
  return c;
}

template <typename F>
void Fields(TrainConfig& c, F&& f) {
  f("steps", c.steps);
  f("batch_size", c.batch_size);
  f("micro_batch", c.micro_batch);
  f("lr", c.lr);
  f("matcher_lr_scale", c.matcher_lr_scale);
  f("warmup_steps", c.warmup_steps);
  f("grad_clip", c.grad_clip);
  f("keypoints", c.keypoints);
  f("positive_threshold", c.positive_threshold);
  f("negative_threshold", c.negative_threshold);
  f("match_threshold", c.match_threshold);
  f("deep_supervision", c.deep_supervision);
  f("matcher_weight", c.matcher_weight);
  f("matcher_trains_backbone", c.matcher_trains_backbone);
  f("detector_weight", c.detector_weight);
  f("descriptor_weight", c.descriptor_weight);
  f("dense_descriptor_weight", c.dense_descriptor_weight);
  f("descriptor_temperature", c.descriptor_temperature);
  f("matcher_init", c.matcher_init);
  f("init_weights", c.init_weights);
  f("init_matcher", c.init_matcher);
  f("freeze_conv1", c.freeze_conv1);
  f("trainable", c.trainable);
  f("precision", c.precision);
  f("teacher", c.teacher);
  f("teacher_kind", c.teacher_kind);
  f("teacher_descriptor_weight", c.teacher_descriptor_weight);
  f("teacher_detector_weight", c.teacher_detector_weight);
  f("teacher_temperature", c.teacher_temperature);
  f("teacher_threshold", c.teacher_threshold);
  f("teacher_nms_radius", c.teacher_nms_radius);
  f("teacher_max_cells", c.teacher_max_cells);
  f("seed", c.seed);
  f("checkpoint_every", c.checkpoint_every);
  f("val_every", c.val_every);
  f("val_dataset", c.val_dataset);
  f("val_pairs", c.val_pairs);
  f("val_repeats", c.val_repeats);
  f("val_keypoints", c.val_keypoints);
  f("export_half", c.export_half);
  f("max_seconds", c.max_seconds);
}

volatile std::sig_atomic_t g_stop = 0;
void OnSignal(int) {
  g_stop = 1;
}

}  // namespace

void TrainConfig::Check() const {
  model.Check();
  data.Check();
  Require(!model.semantic, "train: semantic models (MobileSAM) are not trainable here yet; use fastmapglue");
  Require(!model.matcher.lightglue_head, "train: the loss of Eq. 13-14 needs the MapGlue head (lightglue_head false)");
  Require(steps > 0, "train: steps must be > 0");
  Require(batch_size >= 1 && micro_batch >= 1 && micro_batch <= batch_size,
          "train: need 1 <= micro_batch <= batch_size, got ", micro_batch, " and ", batch_size);
  Require(lr > 0 && warmup_steps >= 0, "train: lr must be > 0 and warmup_steps >= 0");
  Require(matcher_lr_scale > 0, "train: matcher_lr_scale must be > 0");
  Require(keypoints >= 8, "train: keypoints must be >= 8");
  GroundTruthOptions{positive_threshold, negative_threshold}.Check();
  LossOptions{match_threshold}.Check();
  Require(matcher_weight >= 0, "train: matcher_weight must be >= 0");
  Require(dense_descriptor_weight >= 0, "train: dense_descriptor_weight must be >= 0");
  Require(precision == "fp32" || precision == "bf16" || precision == "auto",
          "train: precision must be fp32, bf16 or auto, not '", precision, "'");
  Require(matcher_init == "identity" || matcher_init == "random", "train: matcher_init must be identity or random, not '",
          matcher_init, "'");
  Require(init_weights.empty() || fs::is_regular_file(init_weights), "train: init_weights ", init_weights,
          " does not exist");
  const bool distil = !teacher.empty() && (teacher_descriptor_weight > 0 || teacher_detector_weight > 0);
  Require(matcher_weight > 0 || descriptor_weight > 0 || detector_weight > 0 || dense_descriptor_weight > 0 || distil,
          "train: every loss weight is 0");
  if (!teacher.empty()) {
    Require(fs::is_regular_file(teacher), "train: teacher ", teacher, " does not exist");
    if (!teacher_kind.empty()) AlikeConfig::Named(teacher_kind);
    Require(teacher_descriptor_weight >= 0 && teacher_detector_weight >= 0 && distil,
            "train: teacher_descriptor_weight and teacher_detector_weight must be >= 0, not both 0");
    Require(teacher_temperature > 0, "train: teacher_temperature must be > 0");
    Require(teacher_threshold >= 0 && teacher_threshold < 1, "train: teacher_threshold must be in [0, 1)");
    Require(teacher_nms_radius >= 0, "train: teacher_nms_radius must be >= 0");
    Require(teacher_max_cells >= 2, "train: teacher_max_cells must be >= 2");
  }
  Require(detector_weight >= 0, "train: detector_weight must be >= 0");
  Require(descriptor_weight >= 0 && descriptor_temperature > 0,
          "train: descriptor_weight must be >= 0 and descriptor_temperature > 0");
  Require(checkpoint_every >= 1, "train: checkpoint_every must be >= 1");
  Require(val_every <= 0 || (!val_dataset.empty() && val_repeats >= 1 && val_keypoints >= 8),
          "train: validation needs val_dataset, val_repeats >= 1, val_keypoints >= 8");
  Require(max_seconds >= 0, "train: max_seconds must be >= 0");
}

nlohmann::json TrainConfig::ToJson() const {
  nlohmann::json j;
  j["model"] = model.ToJson();
  j["data"] = DataOptionsToJson(data);
  TrainConfig copy = *this;
  Fields(copy, [&](const char* key, auto& v) { j[key] = v; });
  return j;
}

TrainConfig TrainConfig::FromJson(const nlohmann::json& j) {
  Require(j.is_object(), "train config: expected a JSON object");
  TrainConfig c = Defaults();
  try {
    for (const auto& [key, value] : j.items()) {
      if (key == "model") {
        c.model = ModelConfig::FromJson(value);
      } else if (key == "data") {
        DataOptionsFromJson(value, &c.data);
      } else {
        bool found = false;
        Fields(c, [&](const char* k, auto& v) {
          if (key == k) value.get_to(v), found = true;
        });
        Require(found, "train config: unknown key '", key, "'");
      }
    }
  } catch (const nlohmann::json::exception& e) {
    Fail("train config: ", e.what());
  }
  c.Check();
  return c;
}

namespace {

// Dense outputs of SuperPoint with the detector logits kept (for the auxiliary loss).
struct Dense {
  torch::Tensor logits;       // [B, 65, H/8, W/8]
  torch::Tensor scores;       // [B, H, W] detached probabilities
  torch::Tensor descriptors;  // [B, 256, H/8, W/8] L2-normalised
};

// The bilinear value of a full-resolution map where SampleDescriptors reads each 8 x 8 cell
// (CellPixels): [B, D, H, W] -> [B, D, H/8, W/8], L2-normalised.
torch::Tensor AtCellPixels(const torch::Tensor& map) {
  const int64_t b = map.size(0), h = map.size(2) / 8, w = map.size(3) / 8;
  const torch::Tensor px = CellPixels(h, w).to(map.device());
  // align_corners: -1 and 1 are the centres of the first and last pixel.
  const torch::Tensor scale = torch::tensor({2.0 / (map.size(3) - 1), 2.0 / (map.size(2) - 1)}, px.options());
  const torch::Tensor grid = (px * scale - 1).to(map.scalar_type()).view({1, h, w, 2}).expand({b, h, w, 2});
  const torch::Tensor out = F::grid_sample(map, grid, F::GridSampleFuncOptions().mode(torch::kBilinear).align_corners(true));
  return F::normalize(out, F::NormalizeFuncOptions().p(2).dim(1).eps(1e-12));
}

// At most `max_rows` rows of [N, ...] tensors, evenly spaced (the same rows of each).
torch::Tensor EvenRows(int64_t n, int64_t max_rows, const torch::Device& device) {
  const auto opts = torch::TensorOptions().device(device);
  if (n <= max_rows) return torch::arange(n, opts.dtype(torch::kLong));
  return torch::linspace(0, static_cast<double>(n - 1), max_rows, opts.dtype(torch::kFloat64)).round().to(torch::kLong);
}

// CPU autocast to bfloat16 while alive (convolutions and linear layers run in bf16).
class CpuAutocast {
 public:
  explicit CpuAutocast(bool on) : on_(on) {
    if (!on_) return;
    at::autocast::set_autocast_cpu_dtype(at::kBFloat16);
    at::autocast::set_cpu_enabled(true);
  }
  ~CpuAutocast() {
    if (!on_) return;
    at::autocast::set_cpu_enabled(false);
    at::autocast::clear_cache();
  }
  CpuAutocast(const CpuAutocast&) = delete;
  CpuAutocast& operator=(const CpuAutocast&) = delete;

 private:
  bool on_;
};

Dense RunBackbone(SuperPointNetImpl& net, const torch::Tensor& image, bool bf16) {
  auto pool = [](const torch::Tensor& x) { return F::max_pool2d(x, F::MaxPool2dFuncOptions(2).stride(2)); };
  CpuAutocast autocast(bf16);
  torch::Tensor x = torch::relu(net.conv1b(torch::relu(net.conv1a(image))));
  x = pool(x);
  x = torch::relu(net.conv2b(torch::relu(net.conv2a(x))));
  x = pool(x);
  x = torch::relu(net.conv3b(torch::relu(net.conv3a(x))));
  x = pool(x);
  x = torch::relu(net.conv4b(torch::relu(net.conv4a(x))));
  Dense d;
  d.logits = net.convPb(torch::relu(net.convPa(x))).to(torch::kFloat32);
  {
    torch::NoGradGuard no_grad;
    const torch::Tensor cells = torch::softmax(d.logits, 1);
    const int64_t b = cells.size(0), h = cells.size(2), w = cells.size(3);
    torch::Tensor s = cells.slice(1, 0, 64).permute({0, 2, 3, 1}).reshape({b, h, w, 8, 8});
    d.scores = s.permute({0, 1, 3, 2, 4}).reshape({b, h * 8, w * 8});
  }
  d.descriptors =
      F::normalize(net.convDb(torch::relu(net.convDa(x))).to(torch::kFloat32),
                   F::NormalizeFuncOptions().p(2).dim(1).eps(1e-12));
  return d;
}

torch::Tensor ToImageTensor(const cv::Mat& gray) {
  cv::Mat c = gray.isContinuous() ? gray : gray.clone();
  return torch::from_blob(c.data, {1, 1, c.rows, c.cols}, torch::kFloat32).clone();
}

// Keeps the header and the rows whose first field (a step) is <= `step`.
void TruncateCsv(const std::string& path, int64_t step) {
  std::ifstream in(path);
  if (!in) return;
  std::string line, out;
  bool header = true;
  while (std::getline(in, line)) {
    if (header || (!line.empty() && std::stoll(line.substr(0, line.find(','))) <= step)) out += line + "\n";
    header = false;
  }
  in.close();
  WriteTextAtomically(path, out);
}

void AppendLine(const std::string& path, const std::string& header, const std::string& line) {
  const bool fresh = !fs::exists(path);
  std::ofstream out(path, std::ios::app);
  Require(static_cast<bool>(out), "train: cannot write ", path);
  if (fresh) out << header << "\n";
  out << line << "\n";
}

void ExportNets(const SuperPointNetImpl& sp, const MapGlueNetImpl& matcher, const ModelConfig& model,
                const std::string& path, bool half, const std::string& note) {
  SafeTensors file;
  SaveStateDict(sp, &file, "superpoint.", half);
  SaveStateDict(matcher, &file, "matcher.", half);
  file.metadata["mapglue_config"] = model.ToJson().dump();
  file.metadata["note"] = note;
  WriteSafetensors(path, file);
}

TrainConfig ReadRunConfig(const std::string& dir) {
  const std::string path = (fs::path(dir) / "config.json").string();
  Require(fs::exists(path), "train: ", path, " does not exist (not a run folder?)");
  const std::vector<char> bytes = ReadFileBytes(path);
  try {
    return TrainConfig::FromJson(nlohmann::json::parse(bytes.begin(), bytes.end()));
  } catch (const nlohmann::json::exception& e) {
    Fail(path, ": ", e.what());
  } catch (const Error& e) {
    Fail(path, ": ", e.what());
  }
}

}  // namespace

struct Trainer::Impl {
  TrainConfig config;
  std::string dir;
  torch::Device device{torch::kCPU};
  SuperPointNet sp;
  MapGlueNet matcher{nullptr};
  ALNet teacher{nullptr};  // frozen, eval mode; null without config.teacher
  std::vector<torch::Tensor> sp_params, matcher_params;  // Adam's param groups 0 and 1
  std::unique_ptr<torch::optim::Adam> adam;
  std::unique_ptr<TrainData> data;
  std::unique_ptr<BatchQueue> queue;
  int64_t step = 0, saved_step = -1;
  bool bf16 = false;  // SuperPoint's convolutions under CPU autocast (config.precision)

  std::string Path(const char* name) const { return (fs::path(dir) / name).string(); }

  // Loss of pairs [begin, end) of `batch`, scaled by (end - begin) / batch_size; stats accumulate
  // sums over pairs.
  torch::Tensor MicroLoss(const TrainBatch& batch, size_t begin, size_t end, StepStats* acc);
  void LoadCheckpoint(const std::string& path);
};

torch::Tensor Trainer::Impl::MicroLoss(const TrainBatch& batch, size_t begin, size_t end, StepStats* acc) {
  const TrainConfig& c = config;
  const SuperPointOptions& kpo = c.model.keypoints;
  const int64_t b = static_cast<int64_t>(end - begin);
  std::vector<torch::Tensor> images;
  for (size_t i = begin; i < end; ++i) images.push_back(ToImageTensor(batch[i].image0));
  for (size_t i = begin; i < end; ++i) images.push_back(ToImageTensor(batch[i].image1));
  const torch::Tensor image = torch::cat(images, 0).to(device);  // [2b, 1, S, S]: views 0 then views 1
  const int64_t S = image.size(2), W = image.size(3);
  const Dense dense = RunBackbone(*sp, image, bf16);
  torch::Tensor teacher_cells, teacher_labels;  // [2b, Dt, h, w] descriptors, [2b, h, w] int64 labels
  if (teacher) {
    torch::NoGradGuard no_grad;
    // The views are gray; the teacher wants RGB: the gray value in all three channels.
    torch::Tensor t_scores, t_desc;
    {
      CpuAutocast autocast(bf16);
      std::tie(t_scores, t_desc) = teacher->forward(image.expand({-1, 3, -1, -1}));
    }
    teacher_cells = AtCellPixels(t_desc.to(torch::kFloat32));
    teacher_labels =
        CellLabels(t_scores.to(torch::kFloat32), c.teacher_nms_radius, c.teacher_threshold, kpo.remove_borders);
  }

  // SES keypoints on the current detector (no gradient), descriptors sampled with gradient.
  const int64_t K = c.keypoints;
  std::vector<torch::Tensor> kps(2 * b), descs(2 * b);
  for (int64_t k = 0; k < 2 * b; ++k) {
    torch::Tensor kept;
    {
      torch::NoGradGuard no_grad;
      const torch::Tensor scores = dense.scores[k];
      if (kpo.ses) {
        const torch::Tensor g = image[k][0].slice(0, 0, scores.size(0)).slice(1, 0, scores.size(1));
        kept = AdaptiveNms(scores, RadiusMap(SaliencyMap(g, kpo.alpha), kpo.r_min, kpo.r_max));
      } else {
        kept = SimpleNms(scores.unsqueeze(0), kpo.nms_radius)[0];
      }
      // Threshold 0: always the top K of the NMS survivors, so a detector that is still learning
      // cannot starve the matcher of keypoints (the model's threshold applies at inference).
      kps[k] = SelectKeypoints(kept, 0.0, kpo.remove_borders, static_cast<int>(K)).first;
    }
    descs[k] = SampleDescriptors(kps[k], dense.descriptors.slice(0, k, k + 1));
  }
  auto pad = [&](int64_t from) {
    std::vector<torch::Tensor> kp, de, va;
    for (int64_t k = from; k < from + b; ++k) {
      const int64_t n = kps[k].size(0);
      kp.push_back(torch::cat({kps[k], torch::zeros({K - n, 2}, kps[k].options())}, 0));
      de.push_back(torch::cat({descs[k], torch::zeros({K - n, descs[k].size(1)}, descs[k].options())}, 0));
      va.push_back(torch::arange(K, torch::TensorOptions().device(device)) < n);
    }
    return std::make_tuple(torch::stack(kp), torch::stack(de), torch::stack(va));
  };
  const bool run_matcher = c.matcher_weight > 0;
  std::vector<torch::Tensor> layer_log_p;
  if (run_matcher) {
    MatcherInput in;
    std::tie(in.keypoints0, in.descriptors0, in.valid0) = pad(0);
    std::tie(in.keypoints1, in.descriptors1, in.valid1) = pad(b);
    in.image_size0 = torch::tensor({static_cast<float>(W), static_cast<float>(S)}, in.keypoints0.options())
                         .view({1, 2})
                         .expand({b, 2})
                         .contiguous();
    in.image_size1 = in.image_size0;
    if (!c.matcher_trains_backbone)
      in.descriptors0 = in.descriptors0.detach(), in.descriptors1 = in.descriptors1.detach();
    MatcherOutput out = matcher->forward(in, c.deep_supervision);
    if (c.deep_supervision) {
      for (size_t l = 0; l + 1 < out.layer_descriptors.size(); ++l)
        layer_log_p.push_back(matcher->Head(static_cast<int>(l), out.layer_descriptors[l].first,
                                            out.layer_descriptors[l].second, in.valid0, in.valid1));
    }
    layer_log_p.push_back(out.log_scores);
  }

  // Matching loss per pair and layer; detector targets from the ground truth.
  const GroundTruthOptions gto{c.positive_threshold, c.negative_threshold};
  const LossOptions lo{c.match_threshold};
  torch::Tensor match_loss = torch::zeros({}, image.options());
  std::vector<torch::Tensor> det_logits[2], det_targets[2];  // [0]: projected keypoints, [1]: unmatched ones
  // Detector targets of view k: the cells holding `targets` ([P, 2] float pixels) are pushed to the
  // channel of the target pixel; the keypoints of `negative_mask` to the dustbin.
  auto detector_rows = [&](int64_t k, const torch::Tensor& targets, const torch::Tensor& negative_mask) {
    auto cell_rows = [&](const torch::Tensor& px) {  // [n, 2] int64 (x, y) -> [n, 65] logits
      const torch::Tensor x = px.select(1, 0), y = px.select(1, 1);
      return dense.logits[k]
          .index({torch::indexing::Slice(), torch::div(y, 8, "floor"), torch::div(x, 8, "floor")})
          .t();
    };
    const torch::Tensor t = targets.round().to(torch::kLong);
    det_logits[0].push_back(cell_rows(t));
    det_targets[0].push_back((t.select(1, 1) % 8) * 8 + (t.select(1, 0) % 8));
    const torch::Tensor neg = kps[k].to(torch::kLong).index_select(0, negative_mask.nonzero().squeeze(1));
    det_logits[1].push_back(cell_rows(neg));
    det_targets[1].push_back(torch::full({neg.size(0)}, 64, neg.options()));
  };
  // The keypoints of view `from`, projected into the other view by h; those that land outside the
  // views' (8-aligned) area are dropped.
  auto projected = [&](int64_t from, const Homography& h) {
    const torch::Tensor q = ProjectPoints(kps[from].cpu(), h).round();
    const torch::Tensor inside = (q.select(1, 0) >= 0) & (q.select(1, 0) <= (W / 8) * 8 - 1) &
                                 (q.select(1, 1) >= 0) & (q.select(1, 1) <= (S / 8) * 8 - 1);
    return q.index_select(0, inside.nonzero().squeeze(1)).to(device);
  };
  const cv::Size size(static_cast<int>(W), static_cast<int>(S));
  for (int64_t i = 0; i < b; ++i) {
    const int64_t m = kps[i].size(0), n = kps[b + i].size(0);
    const GroundTruth gt =
        ComputeGroundTruth(kps[i].cpu(), kps[b + i].cpu(), batch[begin + i].H_1_from_0, size, size, gto);
    const torch::Tensor positives = gt.positives.to(device), negative = gt.negative.to(device);
    acc->positives += static_cast<double>(positives.size(0));
    torch::Tensor pair_loss = torch::zeros({}, image.options());
    for (size_t l = 0; l < layer_log_p.size(); ++l) {
      const torch::Tensor lp = layer_log_p[l][i].slice(0, 0, m).slice(1, 0, n);
      const LossTerms t = MatchingLoss(lp, positives, negative, lo);
      pair_loss = pair_loss + t.total;
      if (l + 1 == layer_log_p.size()) {
        acc->loss += t.total.item<double>(), acc->pos += t.pos.item<double>(), acc->neg += t.neg.item<double>();
        acc->fp += t.fp.item<double>(), acc->fn += t.fn.item<double>();
      }
    }
    if (run_matcher) match_loss = match_loss + c.matcher_weight * pair_loss / static_cast<double>(layer_log_p.size());
    if (c.descriptor_weight > 0 && m > 0 && n > 0) {
      // The same loss on the dual softmax of the raw descriptors (before the matcher): a direct
      // signal for the backbone and descriptor head, which start from random weights.
      const torch::Tensor sim = torch::matmul(descs[i], descs[b + i].t()) / c.descriptor_temperature;
      const LossTerms t =
          MatchingLoss(torch::log_softmax(sim, 0) + torch::log_softmax(sim, 1), positives, negative, lo);
      match_loss = match_loss + c.descriptor_weight * t.total;
      acc->descriptor += t.total.item<double>();
    }
    if (c.dense_descriptor_weight > 0) {
      const torch::Tensor dense_loss =
          DenseDescriptorLoss(dense.descriptors[i], dense.descriptors[b + i], batch[begin + i].H_1_from_0, size, size,
                              c.descriptor_temperature);
      match_loss = match_loss + c.dense_descriptor_weight * dense_loss;
      acc->dense += dense_loss.item<double>();
    }
    if (teacher && c.teacher_descriptor_weight > 0) {
      // Cells of both views of the pair together: the teacher's within- and cross-view structure.
      auto rows = [&](const torch::Tensor& maps) {
        return torch::cat({maps[i].flatten(1), maps[b + i].flatten(1)}, 1).t();  // [2 h w, D]
      };
      const torch::Tensor student_rows = rows(dense.descriptors), teacher_rows = rows(teacher_cells);
      const torch::Tensor keep = EvenRows(student_rows.size(0), c.teacher_max_cells, device);
      const torch::Tensor kd = SimilarityDistillationLoss(student_rows.index_select(0, keep),
                                                          teacher_rows.index_select(0, keep), c.teacher_temperature);
      match_loss = match_loss + c.teacher_descriptor_weight * kd;
      acc->teacher_descriptor += kd.item<double>();
    }
    // Detector (repeatability): every keypoint of the other view, projected into this one, pushes
    // the cell it lands in towards the channel of the projected pixel, so each view's detector
    // learns to fire where the other's fires on the same ground. Covisible keypoints with no
    // keypoint of the other view within th_neg are pushed to the dustbin.
    // Not the matched keypoints' own channels: that rewards whatever bin the detector already
    // picks (the shipped detector collapsed to pixel (5, 7) of every cell that way). Not the
    // projections of matched keypoints only either: a match needs a keypoint of this view within
    // 3 px, so those projections cluster around the bins already in use.
    const Homography& h = batch[begin + i].H_1_from_0;
    detector_rows(i, projected(b + i, Invert(h)), (gt.unmatched0 & gt.covisible0).to(device));
    detector_rows(b + i, projected(i, h), (gt.unmatched1 & gt.covisible1).to(device));
  }
  // Balanced: the mean cross-entropy of the projected keypoints and that of the unmatched ones
  // weigh the same (unbalanced, the detector collapses to the dustbin everywhere).
  torch::Tensor det_loss = torch::zeros({}, image.options());
  for (int side = 0; side < 2; ++side) {
    const torch::Tensor logits = torch::cat(det_logits[side], 0);
    if (logits.size(0) > 0) det_loss = det_loss + 0.5 * F::cross_entropy(logits, torch::cat(det_targets[side], 0));
  }
  acc->detector += det_loss.item<double>() * static_cast<double>(b);
  if (teacher && c.teacher_detector_weight > 0) {
    // Mean over the cells of each view, then over the pair's two views; summed over pairs.
    const torch::Tensor per_view =
        F::cross_entropy(dense.logits, teacher_labels, F::CrossEntropyFuncOptions().reduction(torch::kNone))
            .mean({1, 2});
    const torch::Tensor kd = per_view.sum() / 2;
    match_loss = match_loss + c.teacher_detector_weight * kd;
    acc->teacher_detector += kd.item<double>();
  }
  const double scale = 1.0 / static_cast<double>(c.batch_size);
  return (match_loss + c.detector_weight * det_loss * static_cast<double>(b)) * scale;
}

void Trainer::Impl::LoadCheckpoint(const std::string& path) {
  Require(fs::exists(path), "train: no checkpoint ", path, " to resume from");
  torch::serialize::InputArchive ar, a_sp, a_m, a_opt;
  ar.load_from(path, device);
  ar.read("superpoint", a_sp);
  ar.read("matcher", a_m);
  ar.read("optimizer", a_opt);
  sp->load(a_sp);
  matcher->load(a_m);
  adam->load(a_opt);
  torch::Tensor s;
  ar.read("step", s);
  step = s.item<int64_t>();
  saved_step = step;
}

Trainer::Trainer(const TrainConfig& config, const std::string& out_dir, bool resume, const std::string& device)
    : impl_(std::make_unique<Impl>()) {
  Impl& t = *impl_;
  t.dir = out_dir;
  t.device = ParseDevice(device);
  t.config = resume ? ReadRunConfig(out_dir) : config;
  t.config.Check();
  torch::manual_seed(t.config.seed);
  t.sp = SuperPointNet();
  // A resumed run overwrites these from its checkpoint.
  t.sp->InitForTraining();
  t.matcher = MapGlueNet(t.config.model.matcher);
  bool matcher_loaded = false;
  if (!t.config.init_weights.empty()) {
    const SafeTensors file = ReadSafetensors(t.config.init_weights);
    LoadStateDict(*t.sp, file, SuperPointPrefix(file));
    const bool has_matcher = std::any_of(file.tensors.begin(), file.tensors.end(),
                                         [](const auto& kv) { return kv.first.rfind("matcher.", 0) == 0; });
    if (t.config.init_matcher && has_matcher) {
      LoadStateDict(*t.matcher, file, "matcher.");
      matcher_loaded = true;
    }
  }
  if (!matcher_loaded && t.config.matcher_init == "identity")
    t.matcher->InitForTraining(t.config.descriptor_temperature);
  t.sp->to(t.device);
  t.matcher->to(t.device);
  t.bf16 = t.device.is_cpu() && (t.config.precision == "bf16" || (t.config.precision == "auto" && CpuHasBFloat16()));
  if (!t.config.teacher.empty()) {
    t.teacher = LoadAlike(t.config.teacher, t.config.teacher_kind);
    t.teacher->to(t.device);
    for (auto& p : t.teacher->parameters()) p.set_requires_grad(false);
  }
  // `trainable` (names as in a model file) limits what learns; every prefix must name something.
  std::vector<int> prefix_used(t.config.trainable.size(), 0);
  auto learns = [&](const std::string& name) {
    if (t.config.trainable.empty()) return true;
    bool any = false;
    for (size_t i = 0; i < t.config.trainable.size(); ++i)
      if (name.rfind(t.config.trainable[i], 0) == 0) any = true, ++prefix_used[i];
    return any;
  };
  for (auto& p : t.sp->named_parameters()) {
    const bool frozen =
        (t.config.freeze_conv1 && p.key().rfind("conv1", 0) == 0) || !learns("superpoint." + p.key());
    p.value().set_requires_grad(!frozen);
    if (!frozen) t.sp_params.push_back(p.value());
  }
  for (auto& p : t.matcher->named_parameters()) {
    const bool frozen = !learns("matcher." + p.key());
    p.value().set_requires_grad(!frozen);
    if (!frozen) t.matcher_params.push_back(p.value());
  }
  for (size_t i = 0; i < prefix_used.size(); ++i)
    Require(prefix_used[i] > 0, "train: trainable prefix '", t.config.trainable[i],
            "' names no parameter (names look like superpoint.convPa or matcher.transformers.0)");
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(t.sp_params, std::make_unique<torch::optim::AdamOptions>(t.config.lr));
  groups.emplace_back(t.matcher_params,
                      std::make_unique<torch::optim::AdamOptions>(t.config.lr * t.config.matcher_lr_scale));
  t.adam = std::make_unique<torch::optim::Adam>(std::move(groups), torch::optim::AdamOptions(t.config.lr));
  t.data = std::make_unique<TrainData>(t.config.data, t.config.seed);
  if (resume) {
    t.LoadCheckpoint(t.Path("checkpoint.pt"));
    TruncateCsv(t.Path("log.csv"), t.step);
    TruncateCsv(t.Path("val.csv"), t.step);
  } else {
    fs::create_directories(out_dir);
    Require(!fs::exists(t.Path("checkpoint.pt")), "train: ", out_dir,
            " already holds a run (use --resume, or another --out)");
    WriteTextAtomically(t.Path("config.json"), t.config.ToJson().dump(2) + "\n");
    fs::remove(t.Path("log.csv"));
    fs::remove(t.Path("val.csv"));
  }
}

Trainer::~Trainer() = default;

const TrainConfig& Trainer::config() const {
  return impl_->config;
}
int64_t Trainer::step() const {
  return impl_->step;
}

StepStats Trainer::Step() {
  Impl& t = *impl_;
  const TrainConfig& c = t.config;
  Stopwatch watch;
  if (!t.queue) t.queue = std::make_unique<BatchQueue>(*t.data, c.batch_size, t.step);
  const TrainBatch batch = t.queue->Next();
  t.sp->train();
  t.matcher->train();
  t.adam->zero_grad();
  StepStats s;
  s.lr = c.lr * (c.warmup_steps > 0 ? std::min(1.0, static_cast<double>(t.step + 1) / c.warmup_steps) : 1.0);
  auto& groups = t.adam->param_groups();
  static_cast<torch::optim::AdamOptions&>(groups.at(0).options()).lr(s.lr);
  static_cast<torch::optim::AdamOptions&>(groups.at(1).options()).lr(s.lr * c.matcher_lr_scale);
  for (size_t begin = 0; begin < batch.size(); begin += c.micro_batch) {
    const size_t end = std::min(batch.size(), begin + static_cast<size_t>(c.micro_batch));
    t.MicroLoss(batch, begin, end, &s).backward();
  }
  // Each network is clipped on its own: the matcher's gradient, large while it is young, must not
  // set the backbone's clip factor. grad_norm is the norm of both before clipping.
  double squares = 0;
  for (const std::vector<torch::Tensor>* params : {&t.sp_params, &t.matcher_params}) {
    double n = 0;
    if (c.grad_clip > 0) {
      n = torch::nn::utils::clip_grad_norm_(*params, c.grad_clip);  // the norm before clipping
    } else {
      for (const auto& p : *params)
        if (p.grad().defined()) n += p.grad().pow(2).sum().item<double>();
      n = std::sqrt(n);
    }
    squares += n * n;
  }
  const double norm = std::sqrt(squares);
  s.grad_norm = norm;
  if (std::isfinite(norm)) {
    t.adam->step();
  } else {
    std::fprintf(stderr, "\ntrain: step %" PRId64 ": non-finite gradient, update skipped\n", t.step + 1);
  }
  ++t.step;
  const double n = static_cast<double>(batch.size());
  s.step = t.step;
  s.loss /= n, s.pos /= n, s.neg /= n, s.fp /= n, s.fn /= n, s.detector /= n, s.descriptor /= n, s.dense /= n,
      s.positives /= n, s.teacher_descriptor /= n, s.teacher_detector /= n;
  s.seconds = watch.seconds();
  char line[320];
  int len = std::snprintf(line, sizeof line, "%" PRId64 ",%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.1f,%.4g,%.3f,%.3g,%.6f",
                          s.step, s.loss, s.pos, s.neg, s.fp, s.fn, s.detector, s.descriptor, s.positives, s.grad_norm,
                          s.seconds, s.lr, s.dense);
  std::string header = "step,loss,pos,neg,fp,fn,detector,descriptor,positives,grad_norm,seconds,lr,dense";
  if (t.teacher) {  // the columns of a run are fixed by its configuration
    std::snprintf(line + len, sizeof line - len, ",%.6f,%.6f", s.teacher_descriptor, s.teacher_detector);
    header += ",teacher_descriptor,teacher_detector";
  }
  AppendLine(t.Path("log.csv"), header, line);
  return s;
}

double Trainer::LossOn(int64_t step) {
  Impl& t = *impl_;
  torch::NoGradGuard no_grad;
  const TrainBatch batch = t.data->MakeBatch(step, t.config.batch_size);
  StepStats s;
  double total = 0;
  for (size_t begin = 0; begin < batch.size(); begin += t.config.micro_batch) {
    const size_t end = std::min(batch.size(), begin + static_cast<size_t>(t.config.micro_batch));
    total += t.MicroLoss(batch, begin, end, &s).item<double>();
  }
  return total;
}

void Trainer::SaveCheckpoint() {
  Impl& t = *impl_;
  torch::serialize::OutputArchive ar, a_sp, a_m, a_opt;
  t.sp->save(a_sp);
  t.matcher->save(a_m);
  t.adam->save(a_opt);
  ar.write("superpoint", a_sp);
  ar.write("matcher", a_m);
  ar.write("optimizer", a_opt);
  ar.write("step", torch::tensor(t.step, torch::kLong));
  WriteAtomically(t.Path("checkpoint.pt"), [&](const std::string& tmp) { ar.save_to(tmp); });
  ExportNets(*t.sp, *t.matcher, t.config.model, t.Path("model.safetensors"), t.config.export_half,
             "trained by mapglue train, step " + std::to_string(t.step));
  t.saved_step = t.step;
}

std::string Trainer::Validate() {
  Impl& t = *impl_;
  const TrainConfig& c = t.config;
  const std::string model = t.Path("val-model.safetensors");
  ExportNets(*t.sp, *t.matcher, c.model, model, c.export_half, "validation, step " + std::to_string(t.step));
  MethodOptions mo;
  mo.weights = model;
  mo.max_keypoints = c.val_keypoints;
  mo.device = t.device.is_cuda() ? "cuda" : "cpu";
  auto method = MakeLearnedMethod(c.model.name, mo);
  Dataset ds = OpenDataset(c.val_dataset);
  if (!c.val_pairs.empty()) ds = SelectPairs(ds, c.val_pairs);
  EvalOptions eo;
  eo.repeats = c.val_repeats;
  eo.progress = false;
  Stopwatch watch;
  const EvalReport report = RunBenchmark(ds, c.val_dataset, *method, eo);
  std::ostringstream csv, text;
  csv << t.step;
  text << "val step " << t.step << ":";
  for (const auto& d : report.summary) {
    text << " " << DifficultyName(d.difficulty);
    for (double a : d.auc) csv << "," << a, text << " " << a;
  }
  csv << "," << watch.seconds();
  AppendLine(t.Path("val.csv"),
             "step,easy_auc3,easy_auc5,easy_auc10,normal_auc3,normal_auc5,normal_auc10,hard_auc3,hard_auc5,hard_auc10,"
             "seconds",
             csv.str());
  fs::remove(model);
  return text.str();
}

void Trainer::Run() {
  Impl& t = *impl_;
  const TrainConfig& c = t.config;
  g_stop = 0;
  auto old_int = std::signal(SIGINT, OnSignal);
  auto old_term = std::signal(SIGTERM, OnSignal);
  Progress progress("train", c.steps);
  if (t.step > 0) progress.Advance(t.step);
  Stopwatch watch;
  StepStats s;
  while (t.step < c.steps && !g_stop) {
    s = Step();
    char status[320];
    const int len = std::snprintf(
        status, sizeof status,
        "loss %.3f (pos %.3f neg %.4f fp %.3f fn %.3f) desc %.3f dense %.3f det %.3f %.0f pos/pair %.1f s/step", s.loss,
        s.pos, s.neg, s.fp, s.fn, s.descriptor, s.dense, s.detector, s.positives, s.seconds);
    if (t.teacher && len > 0 && len < static_cast<int>(sizeof status))
      std::snprintf(status + len, sizeof status - len, " teacher desc %.3f det %.3f", s.teacher_descriptor,
                    s.teacher_detector);
    progress.Advance(1, status);
    if (t.step % c.checkpoint_every == 0) SaveCheckpoint();
    if (c.val_every > 0 && t.step % c.val_every == 0) std::fprintf(stderr, "\n%s\n", Validate().c_str());
    if (c.max_seconds > 0 && watch.seconds() > c.max_seconds) break;
  }
  if (t.saved_step != t.step) SaveCheckpoint();
  progress.Finish(g_stop ? "stopped by signal, checkpoint written" : "done");
  std::signal(SIGINT, old_int);
  std::signal(SIGTERM, old_term);
}

void ExportCheckpoint(const std::string& run_dir, const std::string& model_path, bool half) {
  const TrainConfig config = ReadRunConfig(run_dir);
  SuperPointNet sp;
  MapGlueNet matcher(config.model.matcher);
  const std::string path = (fs::path(run_dir) / "checkpoint.pt").string();
  Require(fs::exists(path), "train: no checkpoint in ", run_dir);
  torch::serialize::InputArchive ar, a_sp, a_m;
  ar.load_from(path);
  ar.read("superpoint", a_sp);
  ar.read("matcher", a_m);
  sp->load(a_sp);
  matcher->load(a_m);
  torch::Tensor s;
  ar.read("step", s);
  ExportNets(*sp, *matcher, config.model, model_path, half,
             "trained by mapglue train, step " + std::to_string(s.item<int64_t>()));
}

}  // namespace mapglue
