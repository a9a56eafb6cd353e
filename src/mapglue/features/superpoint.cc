#include "mapglue/features/superpoint.h"

#include <torch/torch.h>

#include <cmath>

#include "mapglue/core/error.h"
#include "mapglue/core/timer.h"

namespace mapglue {

namespace F = torch::nn::functional;

namespace {
// A k x k convolution with "same" padding, registered in `module` under `name`.
torch::nn::Conv2d AddConv(torch::nn::Module& module, const char* name, int in, int out, int k) {
  return module.register_module(name, torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, k).padding(k / 2)));
}
// He-normal weights (fan-in; gain 2 before a ReLU, 1 for a layer no ReLU follows), zero bias.
void HeNormal(torch::nn::Conv2d& c, bool relu_follows) {
  const torch::Tensor& w = c->weight;
  const double fan_in = static_cast<double>(w.size(1) * w.size(2) * w.size(3));
  w.normal_(0, std::sqrt((relu_follows ? 2.0 : 1.0) / fan_in));
  c->bias.zero_();
}
}  // namespace

SuperPointNetImpl::SuperPointNetImpl() {
  auto conv = [this](const char* name, int in, int out, int k) { return AddConv(*this, name, in, out, k); };
  conv1a = conv("conv1a", 1, 64, 3);
  conv1b = conv("conv1b", 64, 64, 3);
  conv2a = conv("conv2a", 64, 64, 3);
  conv2b = conv("conv2b", 64, 64, 3);
  conv3a = conv("conv3a", 64, 128, 3);
  conv3b = conv("conv3b", 128, 128, 3);
  conv4a = conv("conv4a", 128, 128, 3);
  conv4b = conv("conv4b", 128, 128, 3);
  convPa = conv("convPa", 128, 256, 3);
  convPb = conv("convPb", 256, 65, 1);
  convDa = conv("convDa", 128, 256, 3);
  convDb = conv("convDb", 256, 256, 1);
}

void SuperPointNetImpl::InitForTraining() {
  torch::NoGradGuard no_grad;
  for (torch::nn::Conv2d* c : {&conv1a, &conv1b, &conv2a, &conv2b, &conv3a, &conv3b, &conv4a, &conv4b, &convPa,
                               &convPb, &convDa, &convDb}) {
    HeNormal(*c, /*relu_follows=*/c != &convPb && c != &convDb);
  }
}

std::vector<torch::Tensor> SuperPointNetImpl::EncodeLevels(const torch::Tensor& image, bool keep_all) {
  std::vector<torch::Tensor> levels{torch::relu(conv1b(torch::relu(conv1a(image))))};
  for (auto [a, b] : {std::pair{conv2a, conv2b}, std::pair{conv3a, conv3b}, std::pair{conv4a, conv4b}}) {
    const torch::Tensor pooled = F::max_pool2d(levels.back(), F::MaxPool2dFuncOptions(2).stride(2));
    if (!keep_all) levels.clear();  // Encode: a level is freed once pooled, as before there were levels
    levels.push_back(torch::relu(b(torch::relu(a(pooled)))));
  }
  return levels;
}

std::vector<torch::Tensor> SuperPointNetImpl::EncodePyramid(const torch::Tensor& image) {
  return EncodeLevels(image, true);
}

torch::Tensor SuperPointNetImpl::Encode(const torch::Tensor& image) {
  return EncodeLevels(image, false).back();
}

torch::Tensor SuperPointNetImpl::DetectorLogits(const torch::Tensor& features) {
  return convPb(torch::relu(convPa(features)));
}

torch::Tensor SuperPointNetImpl::RawDescriptors(const torch::Tensor& features) {
  return convDb(torch::relu(convDa(features)));
}

std::pair<torch::Tensor, torch::Tensor> SuperPointNetImpl::forward(const torch::Tensor& image) {
  const torch::Tensor x = Encode(image);
  return {CellScores(DetectorLogits(x)), NormalizeDescriptors(RawDescriptors(x))};
}

FineNetImpl::FineNetImpl(bool centred_) : centred(centred_) {
  auto conv = [this](const char* name, int in, int out, int k) { return AddConv(*this, name, in, out, k); };
  convF1 = conv("convF1", 64, 16, 1);
  convF2 = conv("convF2", 64, 16, 1);
  convF3 = conv("convF3", 128, 16, 1);
  convF4 = conv("convF4", 128, 16, 1);
  convFa = conv("convFa", 64, 32, 1);
  convFc = conv("convFc", 32, kChannels, 3);
}

torch::Tensor FineNetImpl::forward(const std::vector<torch::Tensor>& levels) {
  Require(levels.size() == 4, "FineNet: expected the encoder's four levels");
  const int64_t h = levels[3].size(2), w = levels[3].size(3);
  torch::nn::Conv2d projections[4] = {convF1, convF2, convF3, convF4};
  std::vector<torch::Tensor> parts;
  for (int k = 0; k < 4; ++k) {
    const int64_t lh = 8 * h >> k, lw = 8 * w >> k;
    const torch::Tensor& level = levels[static_cast<size_t>(k)];
    Require(level.dim() == 4 && level.size(2) >= lh && level.size(3) >= lw,
            "FineNet: level ", k, " is smaller than the last level's ", h, " x ", w, " cells");
    torch::Tensor p = projections[k](level.slice(2, 0, lh).slice(3, 0, lw));
    if (k > 0)
      p = F::interpolate(p, F::InterpolateFuncOptions()
                                .size(std::vector<int64_t>{8 * h, 8 * w})
                                .mode(torch::kBilinear)
                                .align_corners(false));
    parts.push_back(p);
  }
  // Centred: a component shared by every pixel says nothing about where a point is, and left in
  // it can dominate each feature's direction (in the stage-4 head the deepest level's upsampled
  // part does: neighbours 7 px apart have cosine 0.96), so every window's similarities come out
  // nearly flat.
  torch::Tensor f = convFc(torch::relu(convFa(torch::relu(torch::cat(parts, 1)))));
  if (centred) f = f - f.mean({2, 3}, true);
  return F::normalize(f, F::NormalizeFuncOptions().p(2).dim(1).eps(1e-12));
}

void FineNetImpl::InitForTraining() {
  torch::NoGradGuard no_grad;
  for (torch::nn::Conv2d* c : {&convF1, &convF2, &convF3, &convF4, &convFa, &convFc})
    HeNormal(*c, /*relu_follows=*/c != &convFc);
}

namespace {
// Flat indices into an h x w map of the (2r+1)^2 window around each point ([N, 2] px, rounded),
// clamped to the map, and whether each is inside it: both [N, K]; and the window's steps [K, 2].
struct Windows {
  torch::Tensor index, inside, steps;
};
Windows WindowPixels(const torch::Tensor& points, int64_t h, int64_t w, int radius, const torch::Device& device) {
  const auto long_opts = torch::TensorOptions().dtype(torch::kInt64).device(device);
  const torch::Tensor d = torch::arange(-radius, radius + 1, long_opts);
  const std::vector<torch::Tensor> grid = torch::meshgrid({d, d}, "ij");
  const torch::Tensor dy = grid[0].flatten(), dx = grid[1].flatten();
  const torch::Tensor p = torch::round(points.to(device)).to(torch::kInt64);
  const torch::Tensor x = p.select(1, 0).unsqueeze(1) + dx, y = p.select(1, 1).unsqueeze(1) + dy;
  Windows out;
  out.inside = (x >= 0) & (x < w) & (y >= 0) & (y < h);
  out.index = y.clamp(0, h - 1) * w + x.clamp(0, w - 1);
  out.steps = torch::stack({dx, dy}, 1).to(torch::kFloat32);
  return out;
}
}  // namespace

WindowDistribution WindowSoftmax(const torch::Tensor& query, const torch::Tensor& fine1, const torch::Tensor& keypoints1,
                                 int radius, double temperature) {
  Require(fine1.dim() == 3 && query.dim() == 2 && query.size(1) == fine1.size(0) && keypoints1.dim() == 2 &&
              keypoints1.size(0) == query.size(0),
          "WindowCorrelation: expected query [N, C], fine1 [C, H, W] and keypoints1 [N, 2]");
  Require(radius >= 0, "WindowCorrelation: radius must be >= 0, got ", radius);
  Require(temperature > 0, "WindowCorrelation: temperature must be > 0, got ", temperature);
  const int64_t c = fine1.size(0), h = fine1.size(1), w = fine1.size(2), n = query.size(0);
  const Windows win = WindowPixels(keypoints1, h, w, radius, fine1.device());
  if (n == 0) return {torch::zeros({0, win.steps.size(0)}, fine1.options().dtype(torch::kFloat32)), win.steps};
  const torch::Tensor around = fine1.reshape({c, h * w}).index_select(1, win.index.flatten()).view({c, n, -1});
  const torch::Tensor logits =
      torch::einsum("nc,cnk->nk", {query.to(torch::kFloat32), around.to(torch::kFloat32)}) / temperature;
  return {torch::log_softmax(logits.masked_fill(~win.inside, -1e9), 1), win.steps};
}

torch::Tensor WindowCorrelation(const torch::Tensor& query, const torch::Tensor& fine1, const torch::Tensor& keypoints1,
                                int radius, double temperature) {
  return WindowSoftmax(query, fine1, keypoints1, radius, temperature).Mean();
}

torch::Tensor FineAt(const torch::Tensor& fine, const torch::Tensor& keypoints) {
  Require(fine.dim() == 3 && keypoints.dim() == 2, "FineAt: expected fine [C, H, W] and keypoints [N, 2]");
  const int64_t c = fine.size(0), h = fine.size(1), w = fine.size(2);
  if (keypoints.size(0) == 0) return torch::zeros({0, c}, fine.options());
  const torch::Tensor p = torch::round(keypoints.to(fine.device())).to(torch::kInt64);
  const torch::Tensor index = p.select(1, 1).clamp(0, h - 1) * w + p.select(1, 0).clamp(0, w - 1);
  return fine.reshape({c, h * w}).index_select(1, index).t();
}

torch::Tensor CellScores(const torch::Tensor& logits) {
  const torch::Tensor cells = torch::softmax(logits, 1);
  const int64_t b = cells.size(0), h = cells.size(2), w = cells.size(3);
  // Channel c = i * 8 + j of cell (y, x) is pixel (8y + i, 8x + j).
  const torch::Tensor scores = cells.slice(1, 0, 64).permute({0, 2, 3, 1}).reshape({b, h, w, 8, 8});
  return scores.permute({0, 1, 3, 2, 4}).reshape({b, h * 8, w * 8});
}

torch::Tensor NormalizeDescriptors(const torch::Tensor& raw) {
  return F::normalize(raw, F::NormalizeFuncOptions().p(2).dim(1).eps(1e-12));
}

namespace {
// Max over the (2r+1)^2 window, as two 1-d passes (the max is separable: O(r) instead of O(r^2) per
// pixel, and exactly the same values). Padding is -inf, so border pixels compete only with real ones.
torch::Tensor MaxPool(const torch::Tensor& x, int radius) {
  const int64_t k = 2 * radius + 1;
  const torch::Tensor rows = F::max_pool2d(x, F::MaxPool2dFuncOptions({1, k}).stride(1).padding({0, radius}));
  return F::max_pool2d(rows, F::MaxPool2dFuncOptions({k, 1}).stride(1).padding({radius, 0}));
}
}  // namespace

torch::Tensor SimpleNms(const torch::Tensor& scores, int radius) {
  Require(radius >= 0, "NMS radius must be >= 0, got ", radius);
  const torch::Tensor s = scores.unsqueeze(1);
  const torch::Tensor zeros = torch::zeros_like(s);
  torch::Tensor max_mask = s == MaxPool(s, radius);
  for (int pass = 0; pass < 2; ++pass) {
    const torch::Tensor suppressed = MaxPool(max_mask.to(s.scalar_type()), radius) > 0;
    const torch::Tensor s2 = torch::where(suppressed, zeros, s);
    max_mask = max_mask | ((s2 == MaxPool(s2, radius)) & ~suppressed);
  }
  return torch::where(max_mask, s, zeros).squeeze(1);
}

torch::Tensor SaliencyMap(const torch::Tensor& gray, double alpha, double eps) {
  Require(gray.dim() == 2, "SaliencyMap: expected a [H, W] image");
  const auto opts = gray.options();
  const torch::Tensor kx = torch::tensor({-1.f, 0.f, 1.f, -2.f, 0.f, 2.f, -1.f, 0.f, 1.f}, opts).view({1, 1, 3, 3});
  const torch::Tensor ky = kx.transpose(2, 3).contiguous();
  // Reflect-101 borders, as OpenCV's Sobel.
  const torch::Tensor padded = F::pad(gray.view({1, 1, gray.size(0), gray.size(1)}),
                                      F::PadFuncOptions({1, 1, 1, 1}).mode(torch::kReflect));
  const torch::Tensor gx = F::conv2d(padded, kx), gy = F::conv2d(padded, ky);
  const torch::Tensor g = torch::sqrt(gx * gx + gy * gy).view({gray.size(0), gray.size(1)});
  const torch::Tensor g_min = g.min(), g_max = g.max();
  return torch::pow((g - g_min) / (g_max - g_min + eps), alpha);
}

torch::Tensor RadiusMap(const torch::Tensor& saliency, double r_min, double r_max) {
  return r_min + (1.0 - saliency) * (r_max - r_min);
}

torch::Tensor AdaptiveNms(const torch::Tensor& scores, const torch::Tensor& radius) {
  Require(scores.dim() == 2 && scores.sizes() == radius.sizes(), "AdaptiveNms: scores and radius must be [H, W]");
  const torch::Tensor r = torch::round(radius).to(torch::kInt64);
  const int r_lo = static_cast<int>(r.min().item<int64_t>()), r_hi = static_cast<int>(r.max().item<int64_t>());
  Require(r_lo >= 0, "AdaptiveNms: negative radius");
  const torch::Tensor s = scores.view({1, 1, scores.size(0), scores.size(1)});
  // Window maxima for every radius up to r_hi, grown one pixel per step (a 3-tap max of the previous
  // radius' maxima); each pixel compares against the window of its own radius.
  torch::Tensor keep = torch::zeros(scores.sizes(), scores.options().dtype(torch::kBool));
  torch::Tensor window_max = s;
  for (int k = 1; k <= r_hi; ++k) {
    window_max = MaxPool(window_max, 1);
    if (k >= r_lo) keep = torch::where(r == k, (s == window_max).view(scores.sizes()), keep);
  }
  if (r_lo == 0) keep = torch::where(r == 0, torch::ones_like(keep), keep);
  return torch::where(keep, scores, torch::zeros_like(scores));
}

std::pair<torch::Tensor, torch::Tensor> SelectKeypoints(const torch::Tensor& scores, double threshold, int border,
                                                        int max_keypoints) {
  Require(scores.dim() == 2, "SelectKeypoints: expected [H, W] scores");
  torch::Tensor s = scores;
  if (border > 0) {
    s = scores.clone();
    const int64_t h = s.size(0), w = s.size(1);
    s.slice(0, 0, std::min<int64_t>(border, h)).fill_(-1);
    s.slice(0, std::max<int64_t>(h - border, 0), h).fill_(-1);
    s.slice(1, 0, std::min<int64_t>(border, w)).fill_(-1);
    s.slice(1, std::max<int64_t>(w - border, 0), w).fill_(-1);
  }
  const torch::Tensor yx = torch::nonzero(s > threshold);  // raster order
  torch::Tensor values = s.index({yx.select(1, 0), yx.select(1, 1)});
  torch::Tensor kept = yx;
  const int64_t k = std::min<int64_t>(max_keypoints, values.size(0));
  const auto top = torch::topk(values, k, /*dim=*/0, /*largest=*/true, /*sorted=*/true);
  values = std::get<0>(top);
  kept = yx.index_select(0, std::get<1>(top));
  const torch::Tensor xy = kept.flip({1}).to(scores.scalar_type());
  return {xy, values};
}

SelectedKeypoints DetectKeypoints(const torch::Tensor& scores, const torch::Tensor& gray, const KeypointConfig& config,
                                  double threshold, int max_keypoints, const torch::Tensor& allowed) {
  SelectedKeypoints out;
  torch::Tensor kept;
  if (config.ses) {
    Stopwatch watch;
    const torch::Tensor g = gray.slice(0, 0, scores.size(0)).slice(1, 0, scores.size(1)).to(scores.device());
    out.saliency = SaliencyMap(g, config.alpha);
    const torch::Tensor radius = RadiusMap(out.saliency, config.r_min, config.r_max);
    out.saliency_seconds = watch.seconds();
    kept = AdaptiveNms(scores, radius);
  } else {
    kept = SimpleNms(scores.unsqueeze(0), config.nms_radius)[0];
  }
  if (allowed.defined()) {
    Require(allowed.dim() == 2 && allowed.size(0) >= scores.size(0) && allowed.size(1) >= scores.size(1),
            "DetectKeypoints: the allowed mask must be [H', W'] at least the scores' size");
    const torch::Tensor here =
        allowed.slice(0, 0, scores.size(0)).slice(1, 0, scores.size(1)).to(scores.device()) != 0;
    kept = kept.masked_fill(~here, -1);  // below any threshold, as SelectKeypoints' border
  }
  std::tie(out.keypoints, out.scores) = SelectKeypoints(kept, threshold, config.remove_borders, max_keypoints);
  return out;
}

torch::Tensor SampleDescriptors(const torch::Tensor& keypoints, const torch::Tensor& dense, int stride) {
  const int64_t d = dense.size(1), h = dense.size(2), w = dense.size(3);
  if (keypoints.size(0) == 0) return torch::zeros({0, d}, dense.options());
  const double s = stride;
  const torch::Tensor size = torch::tensor({static_cast<float>(w * s - s / 2 - 0.5), static_cast<float>(h * s - s / 2 - 0.5)},
                                           keypoints.options());
  torch::Tensor grid = (keypoints - static_cast<float>(s / 2 - 0.5)) / size;
  grid = (grid * 2 - 1).view({1, 1, -1, 2}).to(dense.scalar_type());
  torch::Tensor out = F::grid_sample(dense, grid,
                                     F::GridSampleFuncOptions().mode(torch::kBilinear).align_corners(true).padding_mode(torch::kZeros));
  out = out.view({d, -1}).t();
  return F::normalize(out, F::NormalizeFuncOptions().p(2).dim(1).eps(1e-12));
}

torch::Tensor CellPixels(int64_t h, int64_t w, int stride) {
  const double s = stride;
  auto axis = [&](int64_t n) {
    const double step = n > 1 ? (n * s - s / 2 - 0.5) / static_cast<double>(n - 1) : 0.0;
    return torch::arange(n, torch::kFloat64) * step + (s / 2 - 0.5);
  };
  const std::vector<torch::Tensor> g = torch::meshgrid({axis(h), axis(w)}, "ij");
  return torch::stack({g[1].flatten(), g[0].flatten()}, 1);
}

}  // namespace mapglue
