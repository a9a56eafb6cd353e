// The annotation pipeline on a large synthetic pair (not run by ctest).
//   bench_annotate make DIR [SIDE]   writes DIR/src.tif (map), DIR/ref.tif (aerial warped by a known
//                                    H; TIFF), DIR/points.csv (200 noisy control points)
//                                    and DIR/truth.txt; SIDE defaults to 10000 (2 x 2 scenes)
//   bench_annotate run DIR OUT       runs the whole pipeline (as `mapglue annotate run`) and prints
//                                    the time, the peak memory (getrusage ru_maxrss) and the tile
//                                    errors against the truth
#include <sys/resource.h>

#include <chrono>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <opencv2/imgproc.hpp>
#include <random>
#include <string>

#include "mapglue/annotate/annotate.h"
#include "mapglue/core/error.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/io/image.h"

namespace {

using namespace mapglue;

Homography TrueHomography(const cv::Size& size) {
  return Normalize(PerspectiveAboutCentre(size, 2e-6, -1.5e-6) * SimilarityAboutCentre(size, 3, 1.02, 40, -25));
}

int Make(const std::string& dir, int side) {
  const auto t0 = std::chrono::steady_clock::now();
  const cv::Size size(side, side);
  cv::Mat map(size, CV_8UC3), aerial(size, CV_8UC3);
  const int half = (side + 1) / 2;
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < 2; ++c) {
      const cv::Rect cell(c * half, r * half, std::min(half, side - c * half), std::min(half, side - r * half));
      SceneOptions o;
      o.size = cell.size();
      o.seed = 100 + r * 2 + c;
      const SyntheticScene s = GenerateScene(o);
      s.map.copyTo(map(cell));
      s.aerial.copyTo(aerial(cell));
    }
  const Homography H = TrueHomography(size);
  cv::Mat ref;
  cv::warpPerspective(aerial, ref, cv::Mat(H), size);
  aerial.release();
  SaveImage(dir + "/src.tif", map);  // striped TIFF: GDAL reads windows of it
  map.release();
  SaveImage(dir + "/ref.tif", ref);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0, side - 1);
  std::normal_distribution<double> noise(0, 1.5);
  std::ofstream csv(dir + "/points.csv");
  csv << "x_src,y_src,x_ref,y_ref\n" << std::setprecision(10);
  for (int n = 0; n < 200;) {
    const cv::Point2d p(u(rng), u(rng));
    cv::Point2d q = Project(H, p);
    if (q.x < 0 || q.y < 0 || q.x > side - 1 || q.y > side - 1) continue;
    q += cv::Point2d(noise(rng), noise(rng));
    if (n < 4) q += cv::Point2d(60, -45);  // gross outliers
    csv << p.x << "," << p.y << "," << q.x << "," << q.y << "\n";
    ++n;
  }
  std::ofstream truth(dir + "/truth.txt");
  truth << std::setprecision(17);
  for (int r = 0; r < 3; ++r) truth << H(r, 0) << " " << H(r, 1) << " " << H(r, 2) << "\n";
  std::cout << "made " << side << " x " << side << " pair in "
            << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s\n";
  return 0;
}

int Run(const std::string& dir, const std::string& out) {
  const auto t0 = std::chrono::steady_clock::now();
  const CoarseResult coarse = EstimateCoarse(ReadControlPoints(dir + "/points.csv"));
  AnnotateOptions options;
  const AnnotateSummary s = AnnotateScene(dir + "/src.tif", dir + "/ref.tif", coarse.H_ref_from_src, out, options);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  Homography H;
  std::ifstream in(dir + "/truth.txt");
  for (int r = 0; r < 3; ++r) in >> H(r, 0) >> H(r, 1) >> H(r, 2);
  double sum = 0, worst = 0, sum_coarse = 0;
  int n = 0;
  for (const auto& t : s.records) {
    if (t.status != "kept" || s.processed == 0) continue;
    const Homography truth = TileHomography(H, t.src_rect.tl(), t.ref_rect.tl());
    const double e = MeanCornerError(t.H, truth, t.src_rect.size());
    sum += e;
    sum_coarse += MeanCornerError(t.H_coarse, truth, t.src_rect.size());
    worst = std::max(worst, e);
    ++n;
  }
  std::cout << "coarse: RMS " << coarse.rms_px << " px, corner error "
            << MeanCornerError(coarse.H_ref_from_src, H, cv::Size(10000, 10000)) << " px\n"
            << "tiles " << s.tiles << ": kept " << s.kept << ", rejected " << s.rejected << ", skipped outside "
            << s.skipped_outside << ", empty " << s.skipped_empty << " (" << s.processed << " processed, " << s.resumed
            << " resumed)\n"
            << "time " << seconds << " s (" << seconds / std::max(1, s.processed) << " s per processed tile), peak RSS "
            << usage.ru_maxrss / 1024.0 << " MiB\n";
  if (n > 0)
    std::cout << "kept tiles: mean corner error coarse " << sum_coarse / n << " px -> refined " << sum / n
              << " px, worst " << worst << " px\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const std::string mode = argc > 1 ? argv[1] : "";
    if (mode == "make" && argc >= 3) return Make(argv[2], argc > 3 ? std::stoi(argv[3]) : 10000);
    if (mode == "run" && argc >= 4) return Run(argv[2], argv[3]);
    std::cerr << "usage: bench_annotate make DIR [SIDE] | bench_annotate run DIR OUT\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "bench_annotate: " << e.what() << "\n";
    return 1;
  }
}
