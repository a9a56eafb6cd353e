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
//   bench_register sources DIR N SIDE
//       DIR/src_K.tif (K = 1..N): REF's full-resolution pixels around one point off its centre,
//       gray, turned by 8 + 2 K degrees and shifted by 24 K px, SIDE x SIDE; a rough world file
//       DIR/src_K.tfw (north up, 120 REF px off) and DIR/truth_K.txt (for the batch benchmark).
//   bench_register check DIR REPORT [TRUTH]
//       prints the mean corner error of report.json's model against the truth (DIR/truth.txt or
//       TRUTH; REF px and m).
#include <cpl_string.h>
#include <gdal.h>
#include <gdal_utils.h>

#include <chrono>
#include <cmath>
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

// Writes H (3 rows) and a rough world file for a SRC whose truth is H (north up, 120 px off).
void WriteTruth(const Homography& H, const std::string& truth_path, const std::string& tfw_path) {
  std::ofstream truth(truth_path);
  truth << std::setprecision(17);
  for (int i = 0; i < 3; ++i) truth << H(i, 0) << " " << H(i, 1) << " " << H(i, 2) << "\n";
  const cv::Point2d tl = Project(H, cv::Point2d(0, 0)) + cv::Point2d(120, -120);
  std::ofstream tfw(tfw_path);
  tfw << std::setprecision(15) << 0.5 << "\n0\n0\n"
      << -0.5 << "\n"
      << 500000.0 + (tl.x + 0.5) * 0.5 << "\n"
      << 4400000.0 - (tl.y + 0.5) * 0.5 << "\n";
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
  // A rough world file: north up, SRC's top-left where the truth puts it, 120 REF px off.
  WriteTruth(H, dir + "/truth.txt", dir + "/src.tfw");
  std::cout << "made REF " << ref_side << " x " << ref_side << ", SRC " << src_side << " x " << src_side << " in "
            << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s\n";
  return 0;
}

int Sources(const std::string& dir, int n, int side) {
  GDALAllRegister();
  GDALSetCacheMax64(int64_t(256) << 20);
  const std::string ref = dir + "/ref.tif";
  GDALDatasetH ds = GDALOpen(ref.c_str(), GA_ReadOnly);
  Require(ds != nullptr, ref, ": cannot open (run make first)");
  const int w = GDALGetRasterXSize(ds), h = GDALGetRasterYSize(ds);
  const int read = static_cast<int>(std::ceil(side * 1.5)) + 400;
  const cv::Point2d centre(w * 0.45, h * 0.55);
  const cv::Rect window(static_cast<int>(centre.x) - read / 2, static_cast<int>(centre.y) - read / 2, read, read);
  Require(window.x >= 0 && window.y >= 0 && window.x + read <= w && window.y + read <= h, ref,
          ": too small for sources of ", side, " px");
  cv::Mat rgb(read, read, CV_8UC3);
  int bands[3] = {1, 2, 3};
  Require(GDALDatasetRasterIO(ds, GF_Read, window.x, window.y, read, read, rgb.data, read, read, GDT_Byte, 3, bands, 3,
                              static_cast<int>(rgb.step[0]), 1) == CE_None,
          ref, ": cannot read the window");
  GDALClose(ds);
  cv::Mat gray;
  cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
  cv::cvtColor(gray, rgb, cv::COLOR_GRAY2RGB);
  for (int k = 1; k <= n; ++k) {
    // src = T (ref - window origin): turned about the window's centre, shifted.
    const cv::Point2f c(read / 2.f, read / 2.f);
    cv::Mat r = cv::getRotationMatrix2D(c, 8.0 + 2.0 * k, 1.0);
    r.at<double>(0, 2) -= c.x - side / 2.0 + 24.0 * k;
    r.at<double>(1, 2) -= c.y - side / 2.0 - 24.0 * k;
    const Homography T(r.at<double>(0, 0), r.at<double>(0, 1), r.at<double>(0, 2), r.at<double>(1, 0),
                       r.at<double>(1, 1), r.at<double>(1, 2), 0, 0, 1);
    cv::Mat src;
    cv::warpPerspective(rgb, src, cv::Mat(T), cv::Size(side, side), cv::INTER_LINEAR, cv::BORDER_CONSTANT,
                        cv::Scalar(240, 240, 240));
    const std::string stem = dir + "/src_" + std::to_string(k);
    WriteUpsampled(src, side, {}, "", stem + ".tif", false);
    const Homography shift(1, 0, window.x, 0, 1, window.y, 0, 0, 1);
    WriteTruth(Normalize(shift * Invert(T)), dir + "/truth_" + std::to_string(k) + ".txt", stem + ".tfw");
  }
  std::cout << "made " << n << " sources of " << side << " px\n";
  return 0;
}

int Check(const std::string& dir, const std::string& report_path, const std::string& truth_path) {
  Homography H;
  std::ifstream in(truth_path.empty() ? dir + "/truth.txt" : truth_path);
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
    if (mode == "sources" && argc >= 5) return Sources(argv[2], std::stoi(argv[3]), std::stoi(argv[4]));
    if (mode == "check" && argc >= 4) return Check(argv[2], argv[3], argc > 4 ? argv[4] : "");
    std::cerr << "usage: bench_register make DIR REF_SIDE SRC_SIDE [UPSAMPLE [map|pan]] | bench_register sources DIR N "
                 "SIDE | bench_register check DIR REPORT [TRUTH]\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "bench_register: " << e.what() << "\n";
    return 1;
  }
}
