#include "mapglue/register/register.h"

#include <gdal.h>
#include <gdal_utils.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iterator>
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

// src = T ref: `deg` and `scale` about REF's point `at`, which lands on SRC's centre.
Homography SrcFromRefAt(const cv::Point2d& at, const cv::Size& src, double deg, double scale) {
  const cv::Mat r = cv::getRotationMatrix2D(cv::Point2f(float(at.x), float(at.y)), deg, scale);
  const cv::Point2d q((src.width - 1) / 2.0, (src.height - 1) / 2.0);
  return Homography(r.at<double>(0, 0), r.at<double>(0, 1), r.at<double>(0, 2) + q.x - at.x,  //
                    r.at<double>(1, 0), r.at<double>(1, 1), r.at<double>(1, 2) + q.y - at.y,  //
                    0, 0, 1);
}

// REF: a generated scene's gray aerial rendering at scene_side px, upsampled `up` times (so its
// detail is that coarse: large images without generating large scenes), a GeoTIFF in UTM; SRC:
// REF's pixels through src_from_ref, a PNG without georeferencing.
GeoCase UpsampledCase(const std::string& dir, int scene_side, int up, const cv::Size& src_size,
                      const Homography& src_from_ref, uint64_t seed) {
  SceneOptions scene;
  scene.size = {scene_side, scene_side};
  scene.seed = seed;
  const SyntheticScene s = GenerateScene(scene);
  cv::Mat gray, rgb, big;
  cv::cvtColor(s.aerial, gray, cv::COLOR_RGB2GRAY);
  cv::cvtColor(gray, rgb, cv::COLOR_GRAY2RGB);
  cv::resize(rgb, big, cv::Size(scene_side * up, scene_side * up), 0, 0, cv::INTER_LINEAR);
  GeoCase c;
  c.ref = dir + "/ref.tif";
  c.src = dir + "/src.png";
  test::WriteGeoTiff(c.ref, big, kUtmGeotransform, kUtm50N, true);
  cv::Mat warped;
  cv::warpPerspective(big, warped, cv::Mat(src_from_ref), src_size, cv::INTER_AREA, cv::BORDER_CONSTANT,
                      cv::Scalar(240, 240, 240));
  SaveImage(c.src, warped);
  c.ref_from_src = Invert(src_from_ref);
  c.src_size = src_size;
  return c;
}

// A world file beside SRC: north up at REF's resolution, SRC's top-left `off` REF px from the truth.
void WriteRoughWorldFile(const GeoCase& c, const std::string& path, const cv::Point2d& off) {
  const cv::Point2d tl = Project(c.ref_from_src, cv::Point2d(0, 0)) + off;
  const auto& g = kUtmGeotransform;
  std::ofstream(path) << std::setprecision(15) << g[1] << "\n0\n0\n"
                      << g[5] << "\n"
                      << g[0] + (tl.x + 0.5) * g[1] << "\n"
                      << g[3] + (tl.y + 0.5) * g[5] << "\n";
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
  o.max_tiles = 4;  // the four spread out (9, the default, gives 0.010 px in three times the time)
  o.fine = false;
  Registrar coarse_only(Quick(), o);
  const RegisterResult a = coarse_only.Register(c.src, c.ref);
  ASSERT_TRUE(a.success) << a.failure;
  o.fine = true;
  Registrar fine(Quick(), o);
  const RegisterResult b = fine.Register(c.src, c.ref);
  ASSERT_TRUE(b.success) << b.failure;
  EXPECT_TRUE(b.fine_stage);
  // Only 2 grid cells of 1024 px lie whole inside this SRC: the tiles must include edge cells,
  // matched on the part SRC covers (with those 2 alone the fit extrapolated to the corners).
  int used = 0, edge = 0;
  for (const auto& t : b.tiles) {
    used += t.used;
    edge += t.used && t.ref_matched.area() < t.ref_window.area();
    EXPECT_EQ(t.ref_matched & t.ref_window, t.ref_matched);
  }
  EXPECT_EQ(used, 4) << "tiles used";
  EXPECT_GE(edge, 3) << "edge cells used";
  const double ea = CornerError(a.fit.model, c.ref_from_src, c.src_size);
  const double eb = CornerError(b.fit.model, c.ref_from_src, c.src_size);
  std::cout << "large case (REF 2400 x 2200, SRC 2000 x 1900): coarse only " << ea << " px, with " << used
            << " fine tiles (" << edge << " edge cells) " << eb << " px (" << b.seconds.total << " s)\n";
  EXPECT_LT(eb, 0.08);
  EXPECT_LT(eb, 0.6 * ea) << "the fine stage must improve on the coarse match";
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

TEST(Register, FinerCoarseLevelsFindASourceTheFirstCoarseMatchMisses) {
  // REF 2048 px whose detail is 4 px (a 512 px scene upsampled); SRC a 512 px part of it turned by
  // 10 degrees, with a world file 40 px off. With coarse_side 128 and a wide margin the first match
  // sees SRC at about 30 px and fails (at 64 px, coarse_side 256, a learned model can match it
  // already): a model finds nothing there, or an H at about twice the georeferencings' scale from
  // wrong matches clustered on the reduced REF, which georef_scale_tolerance refuses. A finer level
  // reads REF in windows.
  const std::string dir = test::TempDir("register-levels");
  const cv::Size src_size(512, 512);
  const GeoCase c = UpsampledCase(dir, 512, 4, src_size, SrcFromRefAt({1180, 860}, src_size, 10, 1.0), 41);
  WriteRoughWorldFile(c, dir + "/src.pgw", {40, -40});
  RegisterOptions o;
  o.coarse_side = 128;
  o.search_margin = 1024;
  o.tile_size = 512;
  MatchOptions m = Quick();
  m.method = "fastmapglue";  // the learned member alone: SIFT matches this gray pair even at 64 px
  m.rematch = 0;  // the re-match under the first match's rough H rescues it at 64 px already
  Registrar registrar(m, o);
  const RegisterResult r = registrar.Register(c.src, c.ref);
  ASSERT_GE(r.coarse_attempts.size(), 1u);
  ASSERT_FALSE(r.coarse_attempts[0].verified) << "the case must defeat the first coarse match";
  ASSERT_TRUE(r.success) << r.failure;
  ASSERT_GE(r.coarse_attempts.size(), 2u);
  const CoarseAttempt& kept = r.coarse_attempts.back();
  EXPECT_EQ(kept.kind, "level");
  EXPECT_TRUE(kept.verified);
  EXPECT_LT(kept.ref_px_per_px, r.coarse_attempts[0].ref_px_per_px / 1.4);
  EXPECT_LE(kept.windows, o.coarse_windows);
  for (const auto& a : r.coarse_attempts) EXPECT_LE(a.windows, o.coarse_windows);
  EXPECT_TRUE(r.fine_stage);
  const double e = CornerError(r.fit.model, c.ref_from_src, c.src_size);
  std::cout << "finer levels: " << r.coarse_attempts.size() << " attempts, kept 1/" << kept.ref_px_per_px << " with "
            << kept.windows << " windows; corner error " << e << " px (" << r.seconds.total << " s)\n";
  EXPECT_LT(e, 1.5);
}

TEST(Register, ACoarseMatchOffTheGeoreferencedScaleIsRefusedNotKept) {
  // SRC's world file gives it twice its true pixel size, so the georeferencings say 2 REF px per
  // SRC px where the truth is 1. SIFT (scale-invariant, no model involved) finds the true H anyway;
  // it is refused, and registration fails saying why, unless the check is off.
  const std::string dir = test::TempDir("register-off-scale");
  const cv::Size src_size(300, 300);
  const GeoCase c = UpsampledCase(dir, 512, 1, src_size, SrcFromRefAt({256, 256}, src_size, 8, 1.0), 47);
  const cv::Point2d tl = Project(c.ref_from_src, cv::Point2d(0, 0));
  const auto& g = kUtmGeotransform;
  std::ofstream(dir + "/src.pgw") << std::setprecision(15) << 2 * g[1] << "\n0\n0\n"
                                  << 2 * g[5] << "\n"
                                  << g[0] + (tl.x + 0.5) * g[1] << "\n"
                                  << g[3] + (tl.y + 0.5) * g[5] << "\n";
  MatchOptions m = Quick();
  m.method = "sift";
  RegisterOptions o;
  o.search_margin = 1024;
  const RegisterResult refused = Registrar(m, o).Register(c.src, c.ref);
  ASSERT_TRUE(refused.searched_by_georef);
  EXPECT_NEAR(refused.georef_ref_px_per_src_px, 2.0, 0.01);
  EXPECT_FALSE(refused.success);
  EXPECT_NE(refused.failure.find("georeferencings'"), std::string::npos) << refused.failure;
  ASSERT_GE(refused.coarse_attempts.size(), 1u);
  EXPECT_FALSE(refused.coarse_attempts[0].verified);
  o.georef_scale_tolerance = 0;
  const RegisterResult kept = Registrar(m, o).Register(c.src, c.ref);
  ASSERT_TRUE(kept.success) << kept.failure;
  EXPECT_NEAR(kept.ref_px_per_src_px, 1.0, 0.05);
  EXPECT_LT(CornerError(kept.fit.model, c.ref_from_src, c.src_size), 1.5);
  o.georef_scale_tolerance = 1;
  EXPECT_THROW(o.Check(), Error);
}

TEST(Register, ScaleSearchFindsASourceThreeTimesFinerWithoutGeoreferencing) {
  // SRC: 340 px of REF shown at 1020 px (3 SRC px per REF px), turned by 12 degrees, no world
  // file. The first match reads both at 512 px, where SRC's detail is 3 times larger than REF's.
  // The learned matcher alone (SIFT, the default ensemble's other member, is scale-invariant
  // and finds this same-modality pair; on a map it finds nothing).
  const std::string dir = test::TempDir("register-scale");
  const cv::Size src_size(1020, 1020);
  const GeoCase c = UpsampledCase(dir, 1024, 1, src_size, SrcFromRefAt({430, 600}, src_size, 12, 3.0), 43);
  RegisterOptions o;
  o.coarse_side = 512;
  o.tile_size = 512;
  MatchOptions m = Quick();
  m.method = "fastmapglue";
  Registrar registrar(m, o);
  const RegisterResult r = registrar.Register(c.src, c.ref);
  ASSERT_GE(r.coarse_attempts.size(), 1u);
  ASSERT_FALSE(r.coarse_attempts[0].verified) << "the case must defeat the first coarse match";
  ASSERT_TRUE(r.success) << r.failure;
  EXPECT_FALSE(r.searched_by_georef);
  // Every scale of the list was either tried or skipped as the first match's own.
  EXPECT_EQ(r.coarse_attempts.size(), 1 + o.scales.size());
  double kept_scale = 0, best = 1e300;
  for (const auto& a : r.coarse_attempts)
    if (a.kind == "scale" && a.verified && a.log10_nfa < best) best = a.log10_nfa, kept_scale = a.scale;
  EXPECT_GT(kept_scale, 0.2);
  EXPECT_LT(kept_scale, 0.6);                        // 1/4 or 1/2: the neighbours of the true 1/3
  EXPECT_NEAR(r.ref_px_per_src_px, 1.0 / 3, 0.035);  // the coarse model's scale, within about 10 %
  const double e = CornerError(r.fit.model, c.ref_from_src, c.src_size);
  std::cout << "scale search: kept scale " << kept_scale << " (log10 NFA " << best << "); corner error " << e
            << " REF px (" << r.seconds.total << " s)\n";
  EXPECT_LT(e, 1.5);
}

TEST(Register, ASourceTheFirstMatchVerifiesStopsTheSearchThere) {
  // Same scale, no georeferencing: the first coarse match verifies, and nothing else is tried.
  const std::string dir = test::TempDir("register-stop");
  const cv::Size src_size(460, 460);
  const GeoCase c = UpsampledCase(dir, 512, 1, src_size, SrcFromRefAt({256, 256}, src_size, 9, 1.0), 45);
  Registrar registrar(Quick(), RegisterOptions{});
  const RegisterResult r = registrar.Register(c.src, c.ref);
  ASSERT_TRUE(r.success) << r.failure;
  ASSERT_EQ(r.coarse_attempts.size(), 1u);
  EXPECT_EQ(r.coarse_attempts[0].kind, "whole");
  EXPECT_EQ(r.coarse_attempts[0].windows, 1);
  EXPECT_LT(CornerError(r.fit.model, c.ref_from_src, c.src_size), 1.5);
}

// The largest element-wise difference of two models' H.
double MaxDifference(const GcpModel& a, const GcpModel& b) {
  double m = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m = std::max(m, std::abs(a.H(i, j) - b.H(i, j)));
  return m;
}

TEST(Register, ABatchExtractsEachReferenceWindowOnce) {
  // Three sources of one REF (no georeferencing, so every source's first match sees the same REF
  // image, and the fine cells lie on one grid): the second, a copy of the first, extracts nothing;
  // the third, turned differently, extracts at most the cells the others did not cover.
  const std::string dir = test::TempDir("register-batch-cache");
  const cv::Size src_size(900, 900);
  const GeoCase a = UpsampledCase(dir, 700, 2, src_size, SrcFromRefAt({700, 700}, src_size, 6, 1.0), 47);
  const std::string copy = dir + "/copy.png", turned = dir + "/turned.png";
  fs::copy_file(a.src, copy, fs::copy_options::overwrite_existing);
  {
    cv::Mat w;
    const Homography t = SrcFromRefAt({700, 700}, src_size, -8, 1.0);
    cv::warpPerspective(LoadImage(a.ref).rgb, w, cv::Mat(t), src_size, cv::INTER_AREA, cv::BORDER_CONSTANT,
                        cv::Scalar(240, 240, 240));
    SaveImage(turned, w);
  }
  RegisterOptions o;
  o.coarse_side = 512;
  o.tile_size = 512;
  Registrar registrar(Quick(), o);
  const RegisterResult r1 = registrar.Register(a.src, a.ref);
  const RegisterResult r2 = registrar.Register(copy, a.ref);
  const RegisterResult r3 = registrar.Register(turned, a.ref);
  ASSERT_TRUE(r1.success && r2.success && r3.success) << r1.failure << r2.failure << r3.failure;
  ASSERT_TRUE(r1.fine_stage);
  std::cout << "batch: REF feature sets extracted " << r1.ref_features.computed << ", " << r2.ref_features.computed
            << ", " << r3.ref_features.computed << "; reused " << r2.ref_features.memory_hits << ", "
            << r3.ref_features.memory_hits << "\n";
  EXPECT_GE(r1.ref_features.computed, 2);  // the coarse window and at least one cell
  EXPECT_EQ(r1.ref_features.memory_hits, 0);
  EXPECT_EQ(r2.ref_features.computed, 0);
  EXPECT_EQ(r2.ref_features.memory_hits, r1.ref_features.computed);
  EXPECT_GE(r3.ref_features.memory_hits, 2);
  EXPECT_LT(r3.ref_features.computed, r1.ref_features.computed);
  EXPECT_EQ(registrar.ref_feature_stats().computed,
            r1.ref_features.computed + r2.ref_features.computed + r3.ref_features.computed);
  EXPECT_LT(MaxDifference(r1.fit.model, r2.fit.model), 1e-9) << "reused features give the same model";
  EXPECT_LT(CornerError(r3.fit.model, Invert(SrcFromRefAt({700, 700}, src_size, -8, 1.0)), src_size), 1.5);
}

// REF 1024 px (a 512 px scene upsampled twice), SRC 600 px of it turned 7 degrees: one coarse
// window, read at 512 px, and no fine stage (CoarseOnly).
GeoCase CoarseOnlyCase(const std::string& dir) {
  const cv::Size src_size(600, 600);
  return UpsampledCase(dir, 512, 2, src_size, SrcFromRefAt({500, 530}, src_size, 7, 1.0), 49);
}

RegisterOptions CoarseOnly() {
  RegisterOptions o;
  o.coarse_side = 512;
  o.fine = false;
  return o;
}

TEST(Register, AMemberTheEarlyStopSkipsExtractsNoReferenceFeatures) {
  // A gray pair that SIFT (the default ensemble's classical member, run first) matches past the
  // early stop: fastmapglue is skipped, and REF's features are extracted for SIFT alone. Without
  // the early stop both members run and extract; with a cache folder the second run reads SIFT's
  // set from disk and extracts only fastmapglue's.
  const std::string dir = test::TempDir("register-lazy-members");
  const GeoCase c = CoarseOnlyCase(dir);
  RegisterOptions o = CoarseOnly();
  o.cache_dir = dir + "/cache";
  MatchOptions m = Quick();
  ASSERT_EQ(m.method, "fastmapglue+sift");
  const RegisterResult stopped = Registrar(m, o).Register(c.src, c.ref);
  ASSERT_TRUE(stopped.success) << stopped.failure;
  ASSERT_EQ(stopped.coarse.candidates.size(), 2u);
  EXPECT_EQ(stopped.coarse.candidates[1].method, "sift");
  EXPECT_LE(stopped.coarse.candidates[1].log10_nfa, m.stop_nfa);
  EXPECT_TRUE(stopped.coarse.candidates[0].skipped) << "the case must reach the early stop with SIFT";
  EXPECT_EQ(stopped.ref_features.computed, 1) << "only the member that ran extracts REF's features";
  // The cache's entries (each holds its key, which names the member's method).
  auto entries = [&] {
    std::vector<std::string> bytes;
    for (const auto& e : fs::directory_iterator(o.cache_dir)) {
      std::ifstream in(e.path(), std::ios::binary);
      bytes.emplace_back(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }
    return bytes;
  };
  const std::vector<std::string> first = entries();
  ASSERT_EQ(first.size(), 1u);
  EXPECT_NE(first[0].find("sift["), std::string::npos);
  EXPECT_EQ(first[0].find("fastmapglue["), std::string::npos) << "the skipped member's features were extracted";

  m.stop_nfa = 0;  // every member runs
  const RegisterResult all = Registrar(m, o).Register(c.src, c.ref);
  ASSERT_TRUE(all.success) << all.failure;
  EXPECT_FALSE(all.coarse.candidates[0].skipped);
  EXPECT_EQ(all.ref_features.disk_hits, 1) << "SIFT's set, from the first run";
  EXPECT_EQ(all.ref_features.computed, 1) << "fastmapglue's, extracted now";
  EXPECT_EQ(entries().size(), 2u);
}

TEST(Register, DiskCacheGivesIdenticalResultsAndACorruptEntryIsRecomputed) {
  const std::string dir = test::TempDir("register-disk-cache");
  const GeoCase c = CoarseOnlyCase(dir);
  const std::string cache = dir + "/cache";
  fs::remove_all(cache);
  RegisterOptions o = CoarseOnly();
  const RegisterResult plain = Registrar(Quick(), o).Register(c.src, c.ref);
  ASSERT_TRUE(plain.success) << plain.failure;
  o.cache_dir = cache;
  const RegisterResult first = Registrar(Quick(), o).Register(c.src, c.ref);
  ASSERT_TRUE(first.success) << first.failure;
  EXPECT_EQ(first.ref_features.computed, 1);
  EXPECT_EQ(first.ref_features.disk_hits, 0);
  std::vector<fs::path> entries;
  for (const auto& e : fs::directory_iterator(cache)) entries.push_back(e.path());
  ASSERT_EQ(entries.size(), 1u) << "one entry, and no temporary file left";
  const RegisterResult second = Registrar(Quick(), o).Register(c.src, c.ref);
  ASSERT_TRUE(second.success) << second.failure;
  EXPECT_EQ(second.ref_features.computed, 0);
  EXPECT_EQ(second.ref_features.disk_hits, 1);
  EXPECT_TRUE(second.warnings.empty());
  EXPECT_EQ(MaxDifference(plain.fit.model, first.fit.model), 0.0);
  EXPECT_EQ(MaxDifference(plain.fit.model, second.fit.model), 0.0);

  // One byte flipped in the middle of the entry: detected, named, recomputed and rewritten.
  {
    std::fstream f(entries[0], std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(0, std::ios::end);
    const auto size = static_cast<std::streamoff>(f.tellg());
    f.seekg(size / 2);
    char b = 0;
    f.read(&b, 1);
    b = static_cast<char>(b ^ 0x5a);
    f.seekp(size / 2);
    f.write(&b, 1);
  }
  const RegisterResult third = Registrar(Quick(), o).Register(c.src, c.ref);
  ASSERT_TRUE(third.success) << third.failure;
  EXPECT_EQ(third.ref_features.rejected, 1);
  EXPECT_EQ(third.ref_features.computed, 1);
  ASSERT_EQ(third.warnings.size(), 1u);
  EXPECT_NE(third.warnings[0].find(entries[0].string()), std::string::npos) << third.warnings[0];
  EXPECT_NE(third.warnings[0].find("corrupt"), std::string::npos) << third.warnings[0];
  EXPECT_EQ(MaxDifference(plain.fit.model, third.fit.model), 0.0);
  const RegisterResult fourth = Registrar(Quick(), o).Register(c.src, c.ref);
  EXPECT_EQ(fourth.ref_features.disk_hits, 1) << "the recomputed entry was written back";

  // A touched REF (new mtime) is another key: recomputed, not read.
  fs::last_write_time(c.ref, fs::last_write_time(c.ref) + std::chrono::seconds(5));
  const RegisterResult touched = Registrar(Quick(), o).Register(c.src, c.ref);
  EXPECT_EQ(touched.ref_features.computed, 1);
  EXPECT_EQ(touched.ref_features.disk_hits, 0);
}

}  // namespace
}  // namespace mapglue
