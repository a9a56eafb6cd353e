// Speed of the classical baselines' stages on a 640x480 generated aerial image (2048 keypoints),
// and of the robust estimator. Run: ./build/bench/bench_baselines
#include <benchmark/benchmark.h>

#include <opencv2/imgproc.hpp>
#include <random>

#include "mapglue/core/runtime.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/geometry/estimator.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/pipeline/pipeline.h"

namespace mapglue {
namespace {

const Image& TestImage() {
  static const Image image = [] {
    SceneOptions o;
    o.size = {640, 480};
    return ImageFromRgb(GenerateScene(o).aerial);
  }();
  return image;
}

void BM_Extract(benchmark::State& state, const std::string& name) {
  InitRuntime();
  auto method = MakeMethod(name);
  size_t keypoints = 0;
  for (auto _ : state) keypoints = method->extractor().Extract(TestImage()).size();
  state.counters["keypoints"] = static_cast<double>(keypoints);
}

void BM_MatchPair(benchmark::State& state, const std::string& name) {
  InitRuntime();
  auto method = MakeMethod(name);
  std::mt19937_64 rng(1);
  const auto t = SampleTransform(RangesFor(Difficulty::kNormal), TestImage().size(), rng);
  cv::Mat warped;
  cv::warpPerspective(TestImage().rgb, warped, cv::Mat(t.H), TestImage().size());
  const Image source = ImageFromRgb(warped);
  size_t matches = 0;
  for (auto _ : state) matches = MatchPair(*method, source, TestImage()).matches.size();
  state.counters["matches"] = static_cast<double>(matches);
}

void BM_Estimate(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<float> ux(0, 640), uy(0, 480);
  const Homography h = SimilarityAboutCentre({640, 480}, 20, 1.1, 10, 5);
  std::vector<cv::Point2f> p0, p1;
  for (int i = 0; i < n; ++i) {
    const cv::Point2f a(ux(rng), uy(rng));
    p0.push_back(a);
    p1.push_back(i % 2 ? cv::Point2f(ux(rng), uy(rng)) : cv::Point2f(Project(h, cv::Point2d(a))));
  }
  for (auto _ : state) benchmark::DoNotOptimize(EstimateHomography(p0, p1).num_inliers);
}

BENCHMARK_CAPTURE(BM_Extract, sift, std::string("sift"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Extract, orb, std::string("orb"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Extract, akaze, std::string("akaze"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_MatchPair, sift, std::string("sift"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_MatchPair, orb, std::string("orb"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_MatchPair, akaze, std::string("akaze"))->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Estimate)->Arg(100)->Arg(1000)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace mapglue

BENCHMARK_MAIN();
