#include "mapglue/register/register.h"

#include <gdal.h>
#include <gdal_utils.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgproc.hpp>

#include "mapglue/annotate/coarse.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/io/image.h"
#include "mapglue/register/georef_output.h"
#include "test_util.h"

namespace mapglue {
namespace {

namespace fs = std::filesystem;

// UTM zone 50N, 0.5 m pixels, north up.
const std::vector<double> kUtmGeotransform = {500000.0, 0.5, 0.0, 4400000.0, 0.0, -0.5};
constexpr int kUtm50N = 32650;

// src = T ref: a rotation about REF's centre by `deg`, a scale and a shift (an affine map).
Homography SrcFromRef(const cv::Size& ref, double deg, double scale, cv::Point2d shift) {
  const cv::Mat r = cv::getRotationMatrix2D(cv::Point2f(ref.width / 2.f, ref.height / 2.f), deg, scale);
  Homography t(r.at<double>(0, 0), r.at<double>(0, 1), r.at<double>(0, 2) + shift.x,  //
               r.at<double>(1, 0), r.at<double>(1, 1), r.at<double>(1, 2) + shift.y,  //
               0, 0, 1);
  return t;
}

// The shipped model without rotation search and with fewer keypoints (the tests' rotations are
// within 30 degrees; a 2-core CPU runs them in seconds).
MatchOptions Quick() {
  MatchOptions m;
  m.rotations = 1;
  m.model.max_keypoints = 1024;
  return m;
}

// Mean distance of SRC's corners under the model and under the truth, REF pixels.
double CornerError(const GcpModel& model, const Homography& ref_from_src, const cv::Size& src) {
  double e = 0;
  for (const auto& c : Corners(src)) e += cv::norm(model.Forward(c) - Project(ref_from_src, c));
  return e / 4;
}

struct GeoCase {
  std::string ref, src;
  Homography ref_from_src;
  cv::Size src_size;
};

// What SRC shows: the scene's map, or its aerial rendering in gray (a panchromatic source; the
// generated scenes are city grids that repeat, and at a few thousand px the shipped model does not
// find the map in them, so the large cases test the windows and tiles on the easier modality).
enum class Source { kMap, kPanchromatic };

// A generated scene: REF the aerial rendering as a GeoTIFF in UTM, SRC the map (or the gray
// aerial) warped by a known affine map, written as PNG.
GeoCase SyntheticCase(const std::string& dir, cv::Size ref_size, cv::Size src_size, double deg, double scale,
                      uint64_t seed, bool tiled, Source source = Source::kMap) {
  SceneOptions scene;
  scene.size = ref_size;
  scene.seed = seed;
  const SyntheticScene s = GenerateScene(scene);
  GeoCase c;
  c.ref = dir + "/ref.tif";
  c.src = dir + "/src.png";
  test::WriteGeoTiff(c.ref, s.aerial, kUtmGeotransform, kUtm50N, tiled);
  const cv::Point2d shift((src_size.width - ref_size.width) / 2.0, (src_size.height - ref_size.height) / 2.0);
  const Homography t = SrcFromRef(ref_size, deg, scale, shift);
  cv::Mat shown = s.map;
  if (source == Source::kPanchromatic) {
    cv::Mat gray;
    cv::cvtColor(s.aerial, gray, cv::COLOR_RGB2GRAY);
    cv::cvtColor(gray, shown, cv::COLOR_GRAY2RGB);
  }
  cv::Mat warped;
  cv::warpPerspective(shown, warped, cv::Mat(t), src_size, cv::INTER_AREA, cv::BORDER_CONSTANT, cv::Scalar(240, 240, 240));
  SaveImage(c.src, warped);
  c.ref_from_src = Invert(t);
  c.src_size = src_size;
  return c;
}

// The translation that aligns b to a (phase correlation over their central 256 x 256 px, Hanning
// windowed: an even-sized window keeps phaseCorrelate from reporting half a pixel for an image
// against itself).
cv::Point2d Misalignment(const cv::Mat& a, const cv::Mat& b) {
  const int side = std::min(256, std::min(a.cols, a.rows) / 2 * 2);
  const cv::Rect centre((a.cols - side) / 2, (a.rows - side) / 2, side, side);
  cv::Mat window;
  cv::createHanningWindow(window, centre.size(), CV_32F);
  return cv::phaseCorrelate(a(centre), b(centre), window);
}

// Reads a raster's bands 1-3 as gray (CV_32F) and its geotransform.
cv::Mat ReadGray(const std::string& path) {
  cv::Mat gray;
  cv::cvtColor(LoadImage(path).rgb, gray, cv::COLOR_RGB2GRAY);
  gray.convertTo(gray, CV_32F);
  return gray;
}

// The homography of raster pixels (centres) of `out` (geotransform) to REF pixels (geotransform).
Homography RefFromRaster(const std::vector<double>& out, const std::vector<double>& ref) {
  auto centre_based = [](const std::vector<double>& g) {
    return Homography(g[1], g[2], g[0] + 0.5 * (g[1] + g[2]), g[4], g[5], g[3] + 0.5 * (g[4] + g[5]), 0, 0, 1);
  };
  return Invert(centre_based(ref)) * centre_based(out);
}

TEST(Register, GeneratedSceneGivesGeoreferencedOutputsWithinAPixel) {
  const std::string dir = test::TempDir("register-generated");
  const GeoCase c = SyntheticCase(dir, {640, 512}, {560, 480}, 17, 0.9, 31, false);
  RegisterOptions o;
  o.transform = "affine";  // the truth is affine: gcps.vrt warped with -order 1 is then exact too
  Registrar registrar(Quick(), o);
  const RegisterResult r = registrar.Register(c.src, c.ref);
  ASSERT_TRUE(r.success) << r.failure;
  EXPECT_TRUE(r.ref_georef.valid());
  EXPECT_FALSE(r.fine_stage);  // both fit the coarse resolution
  const double error = CornerError(r.fit.model, c.ref_from_src, c.src_size);
  std::cout << "generated scene: corner error " << error << " REF px = " << error * 0.5 << " m\n";
  EXPECT_LT(error, 1.0);

  // georef.tif: in REF's CRS, and its pixels are SRC warped by the truth (within a pixel).
  const std::string tif = dir + "/georef.tif";
  const GeorefTiffInfo info = WriteGeorefTiff(c.src, r.fit.model, r.ref_georef, tif);
  const Georeference written = ReadGeoreference(tif);
  ASSERT_TRUE(written.valid());
  EXPECT_NE(written.wkt.find("32650"), std::string::npos);
  EXPECT_NEAR(written.geotransform[1], 0.5 / 0.9, 0.05);  // about SRC's resolution
  const Homography src_from_out = Invert(c.ref_from_src) * RefFromRaster(written.geotransform, kUtmGeotransform);
  const cv::Mat out_gray = ReadGray(tif);
  cv::Mat expected;
  cv::warpPerspective(ReadGray(c.src), expected, cv::Mat(src_from_out), out_gray.size(),
                      cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
  EXPECT_LT(cv::norm(Misalignment(expected, expected)), 1e-6);
  const cv::Point2d shift = Misalignment(expected, out_gray);
  std::cout << "generated scene: georef.tif against SRC warped by the truth: " << shift << " px\n";
  EXPECT_LT(cv::norm(shift), 0.5) << "georef.tif is off its truth by " << shift;
  EXPECT_EQ(out_gray.size(), info.size);

  // gcps.vrt warped by GDAL (order 1) reproduces georef.tif.
  std::vector<cv::Point2d> s, d;
  for (const auto& p : r.points)
    if (p.inlier) {
      s.push_back(p.src);
      d.push_back(p.ref);
    }
  const std::string vrt = dir + "/gcps.vrt";
  WriteGcpVrt(c.src, s, d, r.ref_georef, vrt);
  GDALDatasetH v = GDALOpen(vrt.c_str(), GA_ReadOnly);
  ASSERT_NE(v, nullptr);
  EXPECT_EQ(GDALGetGCPCount(v), static_cast<int>(s.size()));
  double gt[6];
  EXPECT_NE(GDALGetGeoTransform(v, gt), CE_None) << "the VRT must carry GCPs, not a geotransform";
  const auto& g = written.geotransform;
  std::vector<std::string> args = {"-order", "1", "-r", "bilinear", "-te",
                                   std::to_string(g[0]), std::to_string(g[3] + info.size.height * g[5]),
                                   std::to_string(g[0] + info.size.width * g[1]), std::to_string(g[3]), "-ts",
                                   std::to_string(info.size.width), std::to_string(info.size.height)};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  GDALWarpAppOptions* wo = GDALWarpAppOptionsNew(argv.data(), nullptr);
  const std::string rewarped = dir + "/rewarped.tif";
  GDALDatasetH w = GDALWarp(rewarped.c_str(), nullptr, 1, &v, wo, nullptr);
  GDALWarpAppOptionsFree(wo);
  ASSERT_NE(w, nullptr) << CPLGetLastErrorMsg();
  GDALClose(w);
  GDALClose(v);
  const cv::Point2d shift2 = Misalignment(ReadGray(rewarped), out_gray);
  EXPECT_LT(cv::norm(shift2), 0.1) << "gdalwarp of gcps.vrt differs from georef.tif by " << shift2;

  // gcps.points read back by the annotate reader gives the same transform.
  std::vector<ControlPoint> control;
  for (size_t i = 0; i < s.size(); ++i) control.push_back({s[i], d[i], 0});
  const std::string points = dir + "/gcps.points";
  {
    std::ofstream(points) << QgisPointsText(control, kUtmGeotransform, r.ref_georef.wkt);
  }
  const std::vector<ControlPoint> back = ReadControlPoints(points, kUtmGeotransform);
  ASSERT_EQ(back.size(), control.size());
  for (size_t i = 0; i < back.size(); ++i) {
    EXPECT_LT(cv::norm(back[i].src - control[i].src), 1e-6);
    EXPECT_LT(cv::norm(back[i].ref - control[i].ref), 1e-6);
  }
  GcpFitOptions refit;
  refit.transform = "affine";
  const GcpFitResult again = FitGcpModel(s, d, refit);
  std::vector<cv::Point2d> s2, d2;
  for (const auto& p : back) {
    s2.push_back(p.src);
    d2.push_back(p.ref);
  }
  const GcpFitResult from_file = FitGcpModel(s2, d2, refit);
  ASSERT_TRUE(from_file.success);
  for (const auto& corner : Corners(c.src_size))
    EXPECT_LT(cv::norm(from_file.model.Forward(corner) - r.fit.model.Forward(corner)), 1e-3);
  EXPECT_TRUE(again.success);
}

TEST(Register, RealOpticalMapPairsWithAnArtificialGeotransform) {
  MAPGLUE_REQUIRE_SHARED(srif, "srif/Optical-Map");
  const std::string dir = test::TempDir("register-srif");
  MatchOptions m = Quick();
  m.rotations = -1;  // `register`'s default rotation search
  m.model.max_keypoints = 2048;
  Registrar registrar(m, RegisterOptions{});
  double sum = 0;
  int n = 0;
  for (int pair : {3, 40, 90}) {
    const std::string stem = srif + "/pair" + std::to_string(pair);
    const Image optical = LoadImage(stem + "_1.jpg"), map = LoadImage(stem + "_2.jpg");
    // The dataset's truth: optical (1-based) -> map; in 0-based pixels.
    std::ifstream gt_file(srif + "/gt_" + std::to_string(pair) + ".txt");
    Homography g = Homography::eye();
    for (int i = 0; i < 2; ++i)
      for (int j = 0; j < 3; ++j) gt_file >> g(i, j);
    const Homography map_from_optical = FromOneBased(g);
    const std::string ref = dir + "/ref" + std::to_string(pair) + ".tif", src = dir + "/src" + std::to_string(pair) + ".png";
    test::WriteGeoTiff(ref, optical.rgb, kUtmGeotransform, kUtm50N);
    // SRC: the map turned by 25 degrees, scaled by 0.85 and shifted.
    const Homography t = SrcFromRef(map.size(), 25, 0.85, {10, -6});
    cv::Mat warped;
    cv::warpPerspective(map.rgb, warped, cv::Mat(t), map.size(), cv::INTER_AREA, cv::BORDER_CONSTANT,
                        cv::Scalar(255, 255, 255));
    SaveImage(src, warped);
    const Homography ref_from_src = Invert(map_from_optical) * Invert(t);
    const RegisterResult r = registrar.Register(src, ref);
    ASSERT_TRUE(r.success) << "pair " << pair << ": " << r.failure;
    const double e = CornerError(r.fit.model, ref_from_src, map.size());
    std::cout << "SRIF Optical-Map pair " << pair << ": corner error " << e << " REF px = " << e * 0.5 << " m\n";
    // The dataset's truth is itself about 2 px off (data README): allow that floor.
    EXPECT_LT(e, 8.0) << "pair " << pair;
    sum += e;
    ++n;
  }
  std::cout << "SRIF Optical-Map: mean corner error " << sum / n << " REF px = " << sum / n * 0.5 << " m\n";
}

TEST(Register, LargeImageGoesThroughTheFineTilesAndBeatsTheCoarseMatch) {
  const std::string dir = test::TempDir("register-large");
  const GeoCase c = SyntheticCase(dir, {2400, 2200}, {2000, 1900}, -12, 1.0, 77, true, Source::kPanchromatic);
  RegisterOptions o;
  o.coarse_side = 512;
  o.tile_size = 1024;
  o.fine = false;
  Registrar coarse_only(Quick(), o);
  const RegisterResult a = coarse_only.Register(c.src, c.ref);
  ASSERT_TRUE(a.success) << a.failure;
  o.fine = true;
  Registrar fine(Quick(), o);
  const RegisterResult b = fine.Register(c.src, c.ref);
  ASSERT_TRUE(b.success) << b.failure;
  EXPECT_TRUE(b.fine_stage);
  int used = 0;
  for (const auto& t : b.tiles) used += t.used;
  EXPECT_GE(used, 2) << "tiles used";
  const double ea = CornerError(a.fit.model, c.ref_from_src, c.src_size);
  const double eb = CornerError(b.fit.model, c.ref_from_src, c.src_size);
  std::cout << "large case (REF 2400 x 2200, SRC 2000 x 1900): coarse only " << ea << " px, with " << used
            << " fine tiles " << eb << " px (" << b.seconds.total << " s)\n";
  EXPECT_LT(eb, ea);
  EXPECT_LT(eb, 1.5);
}

TEST(Register, ReferenceWithoutGeoreferencingWorksInPixelsAndRefusesGeorefOutputs) {
  const std::string dir = test::TempDir("register-pixels");
  GeoCase c = SyntheticCase(dir, {512, 448}, {480, 420}, 8, 1.05, 5, false);
  const std::string ref_png = dir + "/ref.png";
  SaveImage(ref_png, LoadImage(c.ref).rgb);
  Registrar registrar(Quick(), RegisterOptions{});
  const RegisterResult r = registrar.Register(c.src, ref_png);
  ASSERT_TRUE(r.success) << r.failure;
  EXPECT_FALSE(r.ref_georef.valid());
  EXPECT_LT(CornerError(r.fit.model, c.ref_from_src, c.src_size), 1.5);
  const nlohmann::json report = RegisterReportJson(r);
  EXPECT_FALSE(report["georeferenced"].get<bool>());
  EXPECT_FALSE(report.contains("rms_map"));
  try {
    WriteGeorefTiff(c.src, r.fit.model, r.ref_georef, dir + "/georef.tif");
    FAIL() << "a georef.tif without a georeferenced REF must be refused";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no georeferencing"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir + "/georef.tif"));
  EXPECT_THROW(WriteGcpVrt(c.src, {{0, 0}}, {{0, 0}}, r.ref_georef, dir + "/gcps.vrt"), Error);
}

TEST(Register, SourceGeoreferencingLimitsTheSearchWindow) {
  const std::string dir = test::TempDir("register-window");
  // REF twice as large as SRC's footprint; SRC carries a rough world file (30 px off).
  const GeoCase c = SyntheticCase(dir, {1024, 1024}, {400, 360}, 0, 1.0, 9, false, Source::kPanchromatic);
  const cv::Point2d offset = Project(c.ref_from_src, cv::Point2d(0, 0)) + cv::Point2d(30, -30);
  const auto& g = kUtmGeotransform;
  std::ofstream(dir + "/src.pgw") << g[1] << "\n0\n0\n" << g[5] << "\n"
                                  << g[0] + (offset.x + 0.5) * g[1] << "\n" << g[3] + (offset.y + 0.5) * g[5] << "\n";
  RegisterOptions o;
  o.search_margin = 100;
  Registrar registrar(Quick(), o);
  const RegisterResult r = registrar.Register(c.src, c.ref);
  ASSERT_TRUE(r.success) << r.failure;
  EXPECT_TRUE(r.searched_by_georef);
  EXPECT_LE(r.search_window.width, 400 + 2 * 100 + 2);
  EXPECT_TRUE(r.search_window.contains(cv::Point(static_cast<int>(offset.x), static_cast<int>(offset.y))));
  EXPECT_LT(CornerError(r.fit.model, c.ref_from_src, c.src_size), 1.5);
}

}  // namespace
}  // namespace mapglue
