// Data and checks for bench_register.sh, the large-image benchmark of `mapglue register` (not run
// by ctest).
//   bench_register make DIR REF_SIDE SRC_SIDE [UPSAMPLE [KIND]]
//       DIR/ref.tif: a generated aerial scene of REF_SIDE / UPSAMPLE px upsampled (GDAL, bilinear)
//       to REF_SIDE x REF_SIDE, a tiled DEFLATE GeoTIFF in UTM 50N with 0.5 m pixels and
//       overviews, written band-block by block (never whole in memory at full size);
//       DIR/src.tif: the scene's map (KIND map) or its aerial rendering in gray (KIND pan, the
//       default: the generated city grids repeat, and the shipped model does not find the map in
//       them at this size) over a window, turned by 8 degrees, upsampled likewise to
//       SRC_SIDE x SRC_SIDE (tiled TIFF) with a rough world file DIR/src.tfw (north up, 120 REF px
//       off); DIR/truth.txt: H_ref_from_src (3 rows).
//   bench_register check DIR REPORT
//       prints the mean corner error of report.json's model against the truth (REF px and m).
#include <cpl_string.h>
#include <gdal.h>
#include <gdal_utils.h>

#include <chrono>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "mapglue/core/error.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/geometry/homography.h"

namespace {

using namespace mapglue;

// Writes `image` (CV_8UC3 RGB) upsampled to `side` x `side` px as a tiled GeoTIFF via a MEM
// dataset and GDALTranslate (GDAL streams the output by blocks).
void WriteUpsampled(const cv::Mat& image, int side, const std::vector<double>& gt_small, const std::string& srs,
                    const std::string& path, bool overviews) {
  GDALDatasetH mem = GDALCreate(GDALGetDriverByName("MEM"), "", image.cols, image.rows, 3, GDT_Byte, nullptr);
  Require(mem != nullptr, "cannot create a MEM dataset");
  int bands[3] = {1, 2, 3};
  Require(GDALDatasetRasterIO(mem, GF_Write, 0, 0, image.cols, image.rows, image.data, image.cols, image.rows, GDT_Byte,
                              3, bands, 3, static_cast<int>(image.step[0]), 1) == CE_None,
          "cannot fill the MEM dataset");
  if (!gt_small.empty()) {
    std::vector<double> gt = gt_small;
    GDALSetGeoTransform(mem, gt.data());
  }
  std::vector<std::string> args = {"-outsize", std::to_string(side), std::to_string(side), "-r", "bilinear",
                                   "-co", "TILED=YES", "-co", "COMPRESS=DEFLATE", "-co", "BIGTIFF=IF_SAFER"};
  if (!srs.empty()) args.insert(args.end(), {"-a_srs", srs});
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  GDALTranslateOptions* o = GDALTranslateOptionsNew(argv.data(), nullptr);
  GDALDatasetH out = GDALTranslate(path.c_str(), mem, o, nullptr);
  GDALTranslateOptionsFree(o);
  GDALClose(mem);
  Require(out != nullptr, path, ": GDALTranslate failed: ", CPLGetLastErrorMsg());
  if (overviews) {
    int levels[6], n = 0;
    for (int f = 2; n < 6 && side / f >= 512; f *= 2) levels[n++] = f;
    Require(GDALBuildOverviews(out, "AVERAGE", n, levels, 0, nullptr, nullptr, nullptr) == CE_None, path,
            ": cannot build overviews");
  }
  GDALClose(out);
}

int Make(const std::string& dir, int ref_side, int src_side, int up, const std::string& kind) {
  const auto t0 = std::chrono::steady_clock::now();
  GDALAllRegister();
  GDALSetCacheMax64(int64_t(256) << 20);
  const int scene_side = ref_side / up, window = src_side / up;
  SceneOptions o;
  o.size = {scene_side, scene_side};
  o.seed = 2024;
  SyntheticScene s = GenerateScene(o);
  Require(kind == "map" || kind == "pan", "KIND must be map or pan, got ", kind);
  if (kind == "pan") {
    cv::Mat gray;
    cv::cvtColor(s.aerial, gray, cv::COLOR_RGB2GRAY);
    cv::cvtColor(gray, s.map, cv::COLOR_GRAY2RGB);
  }
  const double px = 0.5 * up;  // m per scene pixel
  WriteUpsampled(s.aerial, ref_side, {500000.0, px, 0, 4400000.0, 0, -px}, "EPSG:32650", dir + "/ref.tif", true);
  s.aerial.release();
  // SRC: the map around a point off the centre, turned by 8 degrees (scene pixels: w = T q).
  const cv::Point2f centre(scene_side * 0.45f, scene_side * 0.55f);
  cv::Mat r = cv::getRotationMatrix2D(centre, 8.0, 1.0);
  r.at<double>(0, 2) -= centre.x - window / 2.0;
  r.at<double>(1, 2) -= centre.y - window / 2.0;
  const Homography T(r.at<double>(0, 0), r.at<double>(0, 1), r.at<double>(0, 2), r.at<double>(1, 0), r.at<double>(1, 1),
                     r.at<double>(1, 2), 0, 0, 1);
  cv::Mat small;
  cv::warpPerspective(s.map, small, cv::Mat(T), cv::Size(window, window), cv::INTER_AREA, cv::BORDER_CONSTANT,
                      cv::Scalar(240, 240, 240));
  s.map.release();
  WriteUpsampled(small, src_side, {}, "", dir + "/src.tif", false);
  // Upsampling by `up` with GDAL's corner convention: full = up (small + 0.5) - 0.5.
  const Homography A(up, 0, (up - 1) / 2.0, 0, up, (up - 1) / 2.0, 0, 0, 1);
  const Homography H = Normalize(A * Invert(T) * Invert(A));
  std::ofstream truth(dir + "/truth.txt");
  truth << std::setprecision(17);
  for (int i = 0; i < 3; ++i) truth << H(i, 0) << " " << H(i, 1) << " " << H(i, 2) << "\n";
  // A rough world file: north up, SRC's top-left where the truth puts it, 120 REF px off.
  const cv::Point2d tl = Project(H, cv::Point2d(0, 0)) + cv::Point2d(120, -120);
  std::ofstream tfw(dir + "/src.tfw");
  tfw << std::setprecision(15) << 0.5 << "\n0\n0\n" << -0.5 << "\n"
      << 500000.0 + (tl.x + 0.5) * 0.5 << "\n" << 4400000.0 - (tl.y + 0.5) * 0.5 << "\n";
  std::cout << "made REF " << ref_side << " x " << ref_side << ", SRC " << src_side << " x " << src_side << " in "
            << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s\n";
  return 0;
}

int Check(const std::string& dir, const std::string& report_path) {
  Homography H;
  std::ifstream in(dir + "/truth.txt");
  for (int i = 0; i < 3; ++i) in >> H(i, 0) >> H(i, 1) >> H(i, 2);
  std::ifstream rin(report_path);
  const nlohmann::json r = nlohmann::json::parse(rin);
  if (!r.value("success", false)) {
    std::cout << "registration failed: " << r.value("failure", "") << "\n";
    return 1;
  }
  double sum = 0;
  for (const auto& c : r["model"]["src_corners"]) {
    const cv::Point2d src(c["src"][0].get<double>(), c["src"][1].get<double>());
    const cv::Point2d ref(c["ref"][0].get<double>(), c["ref"][1].get<double>());
    sum += cv::norm(ref - Project(H, src));
  }
  const double e = sum / 4;
  int used = 0;
  for (const auto& t : r["fine"]["tiles"]) used += t["used"].get<bool>();
  std::cout << "corner error " << e << " REF px (" << e * 0.5 << " m); tiles used " << used << " of "
            << r["fine"]["tiles"].size() << "; control points " << r["num_inliers"] << " of " << r["num_points"]
            << ", RMS " << r["rms_px"] << " px; seconds " << r["seconds"].dump() << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const std::string mode = argc > 1 ? argv[1] : "";
    if (mode == "make" && argc >= 5)
      return Make(argv[2], std::stoi(argv[3]), std::stoi(argv[4]), argc > 5 ? std::stoi(argv[5]) : 4,
                  argc > 6 ? argv[6] : "pan");
    if (mode == "check" && argc >= 4) return Check(argv[2], argv[3]);
    std::cerr << "usage: bench_register make DIR REF_SIDE SRC_SIDE [UPSAMPLE [map|pan]] | bench_register check DIR "
                 "REPORT\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "bench_register: " << e.what() << "\n";
    return 1;
  }
}
