// The SuperPoint network (DeTone et al. 2018) with submodules named as the reference
// implementation, so an official checkpoint converted to safetensors loads by name, and the
// keypoint selection stages: SuperPoint's max-pool NMS and MapGlue's saliency-guided ANMS (SES).
#pragma once

#include <torch/torch.h>

#include <utility>
#include <vector>

#include "mapglue/features/keypoint_config.h"

namespace mapglue {

class SuperPointNetImpl : public torch::nn::Module {
 public:
  SuperPointNetImpl();

  // image: [B, 1, H, W] gray in [0, 1]. Returns
  //   scores:      [B, 8*(H/8), 8*(W/8)] keypoint probabilities (softmax over 65 channels,
  //                dustbin dropped, cells unfolded to pixels);
  //   descriptors: [B, 256, H/8, W/8], L2-normalised over channels.
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& image);

  // The stages of forward, for training (which needs the detector's logits). image as above.
  torch::Tensor Encode(const torch::Tensor& image);             // [B, 128, H/8, W/8] shared features
  // Encode's four levels, each after its second convolution's ReLU: [B, 64, H, W], [B, 64, H/2,
  // W/2], [B, 128, H/4, W/4] and Encode's [B, 128, H/8, W/8].
  std::vector<torch::Tensor> EncodePyramid(const torch::Tensor& image);
  torch::Tensor DetectorLogits(const torch::Tensor& features);  // [B, 65, H/8, W/8] before the softmax
  torch::Tensor RawDescriptors(const torch::Tensor& features);  // [B, 256, H/8, W/8] before normalisation

  // Weights for training from scratch: He-normal convolutions (fan-in, ReLU gain) with zero biases,
  // the two 1x1 heads with gain 1. Torch's default (uniform, bound 1/sqrt(fan_in)) shrinks the signal
  // about six-fold per ReLU layer, so after ten layers the biases swamp it and every descriptor of
  // a fresh network is nearly the same vector; training then starts from a flat dual softmax.
  void InitForTraining();

  torch::nn::Conv2d conv1a{nullptr}, conv1b{nullptr}, conv2a{nullptr}, conv2b{nullptr}, conv3a{nullptr},
      conv3b{nullptr}, conv4a{nullptr}, conv4b{nullptr}, convPa{nullptr}, convPb{nullptr}, convDa{nullptr},
      convDb{nullptr};

 private:
  // Encode's levels: all four (keep_all), or only the last, each freed once the next is pooled
  // from it (so Encode holds no more than one level at a time).
  std::vector<torch::Tensor> EncodeLevels(const torch::Tensor& image, bool keep_all);
};
TORCH_MODULE(SuperPointNet);

// The fine matching head: sub-pixel positions for matches between keypoints on the 8 px lattice.
// The shipped detector puts every keypoint at one pixel of its 8 x 8 cell, so a match's two
// keypoints are up to about 4 px from corresponding exactly. This head computes a full-resolution
// feature map of each image from the encoder's four levels (EncodePyramid: each projected to 16
// channels and upsampled to full resolution, then two convolutions), so it sees both where
// edges are, at full resolution, and what structure they belong to, from the deeper levels that
// the descriptors were trained on across modalities; a match
// (kp0, kp1) then moves kp1 to the soft-argmax, over the (2 r + 1)^2 window around kp1, of the
// similarity between image0's fine feature at kp0 and image1's around kp1 (WindowCorrelation),
// as the fine stage of LoFTR-type matchers does. Trained on FineMatchLoss (train/loss.h): the
// moved kp1 should be H kp0. Model files keep it under `fine.`.
class FineNetImpl : public torch::nn::Module {
 public:
  static constexpr int kChannels = 16;
  static constexpr int kRadius = 7;  // px of the network's input: the window is 15 x 15
  // Of WindowCorrelation's softmax over the features' cosine similarities (as the descriptors'):
  // the default, and what every shipped head was trained at (ModelConfig::fine_temperature).
  static constexpr double kTemperature = 0.1;

  // centred: the features are centred over the image before their unit length (ModelConfig's
  // fine_centred; the shipped stage-4 head is not).
  explicit FineNetImpl(bool centred = false);
  // levels: EncodePyramid's four, the last [B, 128, h, w] (each level's top-left 8h / 2^k x 8w / 2^k
  // is read); returns [B, kChannels, 8 h, 8 w], L2-normalised over the channels.
  torch::Tensor forward(const std::vector<torch::Tensor>& levels);
  // He-normal convolutions (the output layer with gain 1), zero biases.
  void InitForTraining();

  torch::nn::Conv2d convF1{nullptr}, convF2{nullptr}, convF3{nullptr}, convF4{nullptr}, convFa{nullptr},
      convFc{nullptr};
  bool centred = false;
};
TORCH_MODULE(FineNet);

// Each query's move: the soft-argmax of <query_n, fine1 at p> / temperature over
// the pixels p of the window of radius `radius` around keypoints1_n (pixels outside the map left out), as (dx, dy).
// query: [N, C] (image0's fine features at the matches' keypoints0); fine1: [C, H, W];
// keypoints1: [N, 2] float px, rounded to the window's centre pixel. Returns [N, 2]
// (differentiable in query and fine1).
torch::Tensor WindowCorrelation(const torch::Tensor& query, const torch::Tensor& fine1, const torch::Tensor& keypoints1,
                                int radius = FineNetImpl::kRadius, double temperature = FineNetImpl::kTemperature);

// WindowCorrelation's softmax itself: log_p [N, K] over the K = (2 radius + 1)^2 pixels of each
// window (row-major from the top-left, pixels outside the map about -1e9) and steps [K, 2], each
// pixel's (dx, dy) from the window's centre pixel.
struct WindowDistribution {
  torch::Tensor log_p, steps;
  // The expected step, [N, 2]: WindowCorrelation's move.
  torch::Tensor Mean() const { return torch::matmul(log_p.exp(), steps); }
};
WindowDistribution WindowSoftmax(const torch::Tensor& query, const torch::Tensor& fine1, const torch::Tensor& keypoints1,
                                 int radius = FineNetImpl::kRadius, double temperature = FineNetImpl::kTemperature);

// The fine features at integer pixels: fine [C, H, W], keypoints [N, 2] float px (rounded,
// clamped to the map); returns [N, C].
torch::Tensor FineAt(const torch::Tensor& fine, const torch::Tensor& keypoints);

// forward's scores from the detector logits: softmax over the 65 channels, dustbin dropped, cells
// unfolded to pixels. logits: [B, 65, h, w]; returns [B, 8 h, 8 w].
torch::Tensor CellScores(const torch::Tensor& logits);

// forward's descriptors from RawDescriptors: L2-normalised over channels.
torch::Tensor NormalizeDescriptors(const torch::Tensor& raw);

// SuperPoint's NMS: a pixel is kept when it is the maximum of its (2r+1)^2 window, then two passes
// recover maxima hidden by suppressed neighbours. scores: [B, H, W]; returns the kept scores, 0 elsewhere.
torch::Tensor SimpleNms(const torch::Tensor& scores, int radius);

// SES, Eq. 1: G_norm = ((G - Gmin) / (Gmax - Gmin + eps))^alpha with G the Sobel gradient magnitude.
// gray: [H, W] float. Returns [H, W] in [0, 1].
torch::Tensor SaliencyMap(const torch::Tensor& gray, double alpha, double eps = 1e-8);

// SES, Eq. 2: R = r_min + (1 - G_norm)(r_max - r_min). Returns [H, W] float.
torch::Tensor RadiusMap(const torch::Tensor& saliency, double r_min, double r_max);

// Adaptive NMS: a pixel survives when its score is the maximum of the (2r+1)^2 window with
// r = round(radius(y, x)) (ties kept, as in max-pool NMS). scores, radius: [H, W]; returns the kept
// scores, 0 elsewhere.
torch::Tensor AdaptiveNms(const torch::Tensor& scores, const torch::Tensor& radius);

// Candidates above `threshold` (raster order), away from the border by `border` px, then the top
// `max_keypoints` by score (all of them when fewer). scores: [H, W]. Returns keypoints [N, 2] as
// float (x, y) pixel coordinates and their scores [N], sorted by decreasing score.
std::pair<torch::Tensor, torch::Tensor> SelectKeypoints(const torch::Tensor& scores, double threshold, int border,
                                                        int max_keypoints);

// Keypoint selection of SuperPoint and SES, used by extraction and training alike: SES's adaptive
// NMS (config.ses; radius map of Eq. 2 from the saliency of `gray`, Eq. 1) or SuperPoint's
// fixed-radius NMS, then SelectKeypoints(threshold, config.remove_borders, max_keypoints).
// scores: [H, W]; gray: [H', W'] the network's gray input (H' >= H, W' >= W; its top-left H x W
// is used, on the device of `scores`). threshold: config.detection_threshold at inference.
// allowed: when defined, [H', W'] (non-zero where keypoints may be, e.g. SignalMask; its top-left
// H x W is used): the NMS's maxima elsewhere are dropped before the top max_keypoints are taken.
struct SelectedKeypoints {
  torch::Tensor keypoints;      // [N, 2] float (x, y) pixels, by decreasing score
  torch::Tensor scores;         // [N]
  torch::Tensor saliency;       // [H, W] G_norm of Eq. 1 (SES only, undefined otherwise)
  double saliency_seconds = 0;  // spent on the saliency and radius maps
};
SelectedKeypoints DetectKeypoints(const torch::Tensor& scores, const torch::Tensor& gray, const KeypointConfig& config,
                                  double threshold, int max_keypoints, const torch::Tensor& allowed = {});

// Bilinear descriptor sampling at keypoints, SuperPoint's convention: grid coordinate
// (kp - s/2 + 0.5) / (W*s - s/2 - 0.5) with align_corners, then L2 normalisation.
// keypoints: [N, 2] pixels; dense: [1, D, h, w]; returns [N, D].
torch::Tensor SampleDescriptors(const torch::Tensor& keypoints, const torch::Tensor& dense, int stride = 8);

// The pixel at which SampleDescriptors reads cell (y, x) of an h x w map exactly: SuperPoint's
// formula puts cell c of an n-cell row at (s/2 - 0.5) + c (n s - s/2 - 0.5) / (n - 1), which is
// about s c + s/2 - 0.5 (3.5 for s = 8); the last cell sits at n s - 1, s/2 - 0.5 further out.
// Returns [h w, 2] float64 (x, y) rows, row-major over the cells.
torch::Tensor CellPixels(int64_t h, int64_t w, int stride = 8);

}  // namespace mapglue
