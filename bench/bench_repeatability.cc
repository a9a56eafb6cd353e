// Keypoint repeatability on real pairs (issue: a detector that localizes): each pair's source image
// is warped by an Easy transform of the benchmark (same seeds as `mapglue eval`), keypoints are
// detected in both images, and a keypoint counts as repeated when the other image has one within
// 3 px of its projection by the ground truth (covisible keypoints only, both directions). Also
// the share of keypoints on the most common (x mod 8, y mod 8) position, and how many SES
// keypoints SuperPoint's NMS also selects.
//
// ./build/bench/bench_repeatability MODEL.safetensors DATASET_SPEC PAIRS [ALIKE.pth|-] [KEYPOINTS]
//   e.g. weights/fastmapglue.safetensors srif:../shared/data/srif/Optical-Map 121-150
// Methods: SES and NMS keypoints of the model's SuperPoint, SIFT, and ALIKE (NMS radius 2, the top
// KEYPOINTS of its score map) when a checkpoint is given, each at most KEYPOINTS (default 2,048)
// per image; and "chance": as many points as SES found, uniformly at random, the repeatability a
// set that dense reaches by luck (at 2,048 points on 400 x 400 px about a third). Prints one row
// per method.
#include <torch/torch.h>

#include <cstdio>
#include <string>
#include <map>
#include <opencv2/imgproc.hpp>
#include <random>

#include "mapglue/core/error.h"
#include "mapglue/core/runtime.h"
#include "mapglue/core/safetensors.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/data/dataset.h"
#include "mapglue/features/classical.h"
#include "mapglue/features/superpoint.h"
#include "mapglue/features/superpoint_extractor.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/io/image.h"
#include "mapglue/pipeline/model.h"
#include "mapglue/train/alike.h"
#include "bench_main.h"

namespace mapglue {
namespace {

int g_keypoints = 2048;  // per image (argument 5)
constexpr double kTolerance = 3.0;

using Points = std::vector<cv::Point2f>;

// Covisible points of `a` (mapped by h into an image of `size_b`) with a point of `b` within the tolerance.
std::pair<int, int> Repeated(const Points& a, const Points& b, const Homography& h, const cv::Size& size_b) {
  int covisible = 0, repeated = 0;
  for (const auto& p : a) {
    const cv::Point2d q = Project(h, cv::Point2d(p));
    if (q.x < 0 || q.y < 0 || q.x > size_b.width - 1 || q.y > size_b.height - 1) continue;
    ++covisible;
    for (const auto& r : b) {
      const double dx = r.x - q.x, dy = r.y - q.y;
      if (dx * dx + dy * dy <= kTolerance * kTolerance) {
        ++repeated;
        break;
      }
    }
  }
  return {covisible, repeated};
}

double LatticeShare(const Points& points) {
  std::map<int, int> count;
  int best = 0;
  for (const auto& p : points) {
    const int key = (static_cast<int>(std::lround(p.x)) % 8) * 8 + static_cast<int>(std::lround(p.y)) % 8;
    best = std::max(best, ++count[key]);
  }
  return points.empty() ? 0.0 : static_cast<double>(best) / points.size();
}

Points AlikePoints(ALNet& net, const Image& image) {
  torch::NoGradGuard no_grad;
  const torch::Tensor rgb = RgbToTensor(image.rgb);
  const torch::Tensor scores = net->forward(rgb).first;
  const torch::Tensor kept = SimpleNms(scores, 2)[0];
  const torch::Tensor kp = SelectKeypoints(kept, 0.0, 4, g_keypoints).first;
  Points out;
  const auto a = kp.accessor<float, 2>();
  for (int64_t i = 0; i < kp.size(0); ++i) out.emplace_back(a[i][0], a[i][1]);
  return out;
}

struct Tally {
  int64_t covisible = 0, repeated = 0, keypoints = 0, images = 0;
  double worst_lattice = 0, lattice_sum = 0;
  void Add(const Points& p0, const Points& p1, const Homography& h, const cv::Size& s0, const cv::Size& s1) {
    const auto [c01, r01] = Repeated(p0, p1, h, s1);
    const auto [c10, r10] = Repeated(p1, p0, Invert(h), s0);
    covisible += c01 + c10, repeated += r01 + r10, keypoints += static_cast<int64_t>(p0.size() + p1.size());
    for (const Points* p : {&p0, &p1}) {
      const double share = LatticeShare(*p);
      worst_lattice = std::max(worst_lattice, share), lattice_sum += share, ++images;
    }
  }
};

int Run(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: %s MODEL.safetensors DATASET_SPEC PAIRS [ALIKE.pth|-] [KEYPOINTS]\n", argv[0]);
    return 1;
  }
  if (argc > 5) g_keypoints = std::stoi(argv[5]);
  Require(g_keypoints > 0, "bench_repeatability: KEYPOINTS must be > 0");
  InitRuntime();
  const SafeTensors file = ReadSafetensors(argv[1]);
  auto extractor = [&](bool ses) {
    SuperPointOptions o;
    o.keypoints = ReadModelConfig(file).keypoints;
    o.prefix = SuperPointPrefix(file);
    o.keypoints.ses = ses;
    o.max_keypoints = g_keypoints;
    return std::make_unique<SuperPointExtractor>(o, file);
  };
  auto ses = extractor(true), nms = extractor(false);
  ClassicalOptions so;
  so.kind = ClassicalKind::kSift;
  so.max_keypoints = g_keypoints;
  auto sift = MakeClassicalExtractor(so);
  ALNet alike{nullptr};
  if (argc > 4 && std::string(argv[4]) != "-") alike = LoadAlike(argv[4], "");
  std::mt19937 chance_rng(7);
  auto uniform = [&](size_t n, const cv::Size& size) {
    std::uniform_real_distribution<float> x(0, size.width - 1), y(0, size.height - 1);
    Points out(n);
    for (auto& p : out) p = cv::Point2f(x(chance_rng), y(chance_rng));
    return out;
  };

  Dataset ds = SelectPairs(OpenDataset(argv[2]), argv[3]);
  LoadOptions load;
  load.max_side = 640;
  std::map<std::string, Tally> tally;
  int64_t shared = 0, ses_total = 0;
  for (const auto& pair : ds.pairs) {
    const Image image0 = LoadImage(pair.path0, load), image1 = LoadImage(pair.path1, load);
    const Homography truth = Normalize(image1.from_original * pair.H_1_from_0 * Invert(image0.from_original));
    std::mt19937_64 rng(CellSeed(0, pair.name, Difficulty::kEasy, 0));
    const SampledTransform t = SampleTransform(RangesFor(Difficulty::kEasy), image0.size(), rng);
    cv::Mat warped;
    cv::warpPerspective(image0.rgb, warped, cv::Mat(t.H), image0.size());
    const Image source = ImageFromRgb(warped, pair.path0);
    const Homography h = Normalize(truth * Invert(t.H));  // source -> image1
    auto add = [&](const std::string& name, const Points& p0, const Points& p1) {
      tally[name].Add(p0, p1, h, source.size(), image1.size());
    };
    const Points s0 = ses->Extract(source).keypoints, s1 = ses->Extract(image1).keypoints;
    const Points n0 = nms->Extract(source).keypoints, n1 = nms->Extract(image1).keypoints;
    add("ses", s0, s1);
    add("superpoint-nms", n0, n1);
    add("chance", uniform(s0.size(), source.size()), uniform(s1.size(), image1.size()));
    add("sift", sift->Extract(source).keypoints, sift->Extract(image1).keypoints);
    if (alike) add("alike", AlikePoints(alike, source), AlikePoints(alike, image1));
    for (const auto& [a, b] : {std::make_pair(&s0, &n0), std::make_pair(&s1, &n1)}) {
      ses_total += static_cast<int64_t>(a->size());
      for (const auto& p : *a)
        for (const auto& q : *b)
          if (p == q) {
            ++shared;
            break;
          }
    }
  }
  std::printf("%s, pairs %s, Easy warps, %d px tolerance, at most %d keypoints\n", argv[2], argv[3],
              static_cast<int>(kTolerance), g_keypoints);
  std::printf("%-16s %14s %14s %18s %18s\n", "method", "repeatability", "kp/image", "lattice mean %", "lattice worst %");
  for (const auto& [name, t] : tally)
    std::printf("%-16s %13.1f%% %14.0f %18.1f %18.1f\n", name.c_str(), 100.0 * t.repeated / std::max<int64_t>(1, t.covisible),
                static_cast<double>(t.keypoints) / std::max<int64_t>(1, t.images), 100.0 * t.lattice_sum / std::max<int64_t>(1, t.images),
                100.0 * t.worst_lattice);
  std::printf("SES keypoints also selected by SuperPoint's NMS: %.1f%%\n", 100.0 * shared / std::max<int64_t>(1, ses_total));
  return 0;
}

}  // namespace
}  // namespace mapglue

int main(int argc, char** argv) { return mapglue::bench::RunMain("bench_repeatability", mapglue::Run, argc, argv); }
