#include "test_util.h"

#include "mapglue_build_info.h"
#include "mapglue/core/files.h"

#include <gdal.h>
#include <ogr_srs_api.h>
#include <cpl_string.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

namespace fs = std::filesystem;

namespace mapglue::test {

namespace {

// Where the shared folder is looked for.
std::string SharedDirSetting() {
  const char* env = std::getenv("MAPGLUE_SHARED");
  return env ? env : MAPGLUE_SHARED_DIR;
}

}  // namespace

std::string SharedDir() {
  const std::string dir = SharedDirSetting();
  return fs::is_directory(dir) ? dir : "";
}

std::string SharedFixturePath(const std::string& name) {
  const std::string shared = SharedDir();
  if (shared.empty()) return "";
  const fs::path path = fs::path(shared) / "fixtures" / name;
  return fs::is_regular_file(path) ? path.string() : "";
}

const SafeTensors* SharedFixture(const std::string& name) {
  static std::map<std::string, std::unique_ptr<const SafeTensors>> files;
  static std::mutex mutex;
  const std::lock_guard<std::mutex> lock(mutex);
  auto it = files.find(name);
  if (it == files.end()) {
    const std::string path = SharedFixturePath(name);
    std::unique_ptr<const SafeTensors> file;
    if (!path.empty()) file = std::make_unique<const SafeTensors>(ReadSafetensors(path));
    it = files.emplace(name, std::move(file)).first;
  }
  return it->second.get();
}

std::string AbsentFromShared(const std::string& relative) {
  return (fs::path(SharedDirSetting()) / relative).string() +
         " is absent (set MAPGLUE_SHARED or the CMake cache variable MAPGLUE_SHARED_DIR); skipped";
}

std::string SharedData(const std::string& relative) {
  const std::string shared = SharedDir();
  if (shared.empty()) return "";
  const fs::path p = fs::path(shared) / "data" / relative;
  return fs::exists(p) ? p.string() : "";
}

std::string TempDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() /
                       ("mapglue-test-" + std::to_string(getpid()) + "-" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

int RunCommand(const std::string& command, std::string* output) {
  std::FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (!pipe) return -1;
  std::array<char, 4096> buffer{};
  std::string text;
  size_t n;
  while ((n = std::fread(buffer.data(), 1, buffer.size(), pipe)) > 0) text.append(buffer.data(), n);
  const int status = pclose(pipe);
  if (output) *output = text;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

Homography PerturbCorners(const Homography& h, const cv::Size& size, double px, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> angle(0, 2 * CV_PI);
  std::vector<cv::Point2f> a, b;
  for (const auto& c : Corners(size)) {
    const cv::Point2d q = Project(h, c);
    const double t = angle(rng);
    a.emplace_back(static_cast<float>(c.x), static_cast<float>(c.y));
    b.emplace_back(static_cast<float>(q.x + px * std::cos(t)), static_cast<float>(q.y + px * std::sin(t)));
  }
  return Homography(cv::getPerspectiveTransform(a, b).ptr<double>());
}

std::string EpsgWkt(int epsg) {
  OGRSpatialReferenceH srs = OSRNewSpatialReference(nullptr);
  std::string wkt;
  if (OSRImportFromEPSG(srs, epsg) == OGRERR_NONE) {
    char* text = nullptr;
    if (OSRExportToWkt(srs, &text) == OGRERR_NONE && text) wkt = text;
    CPLFree(text);
  }
  OSRDestroySpatialReference(srs);
  EXPECT_FALSE(wkt.empty()) << "no WKT for EPSG:" << epsg;
  return wkt;
}

void WriteGeoTiff(const std::string& path, const cv::Mat& image, const std::vector<double>& geotransform, int epsg,
                  bool tiled) {
  ASSERT_TRUE(image.type() == CV_8UC3 || image.type() == CV_8UC1) << "WriteGeoTiff: 8-bit RGB or gray only";
  GDALAllRegister();
  char** options = nullptr;
  if (tiled) options = CSLSetNameValue(options, "TILED", "YES");
  const int bands = image.channels();
  GDALDatasetH ds = GDALCreate(GDALGetDriverByName("GTiff"), path.c_str(), image.cols, image.rows, bands, GDT_Byte,
                               options);
  CSLDestroy(options);
  ASSERT_NE(ds, nullptr) << path << ": " << CPLGetLastErrorMsg();
  if (geotransform.size() == 6) {
    std::vector<double> gt = geotransform;
    GDALSetGeoTransform(ds, gt.data());
  }
  if (epsg) GDALSetProjection(ds, EpsgWkt(epsg).c_str());
  int band_list[3] = {1, 2, 3};
  const CPLErr err = GDALDatasetRasterIO(ds, GF_Write, 0, 0, image.cols, image.rows, const_cast<uchar*>(image.data),
                                         image.cols, image.rows, GDT_Byte, bands, band_list, bands,
                                         static_cast<int>(image.step[0]), 1);
  GDALClose(ds);
  ASSERT_EQ(err, CE_None) << path << ": " << CPLGetLastErrorMsg();
}

nlohmann::json ReadJson(const std::string& path) {
  const std::vector<char> bytes = ReadFileBytes(path);
  return nlohmann::json::parse(bytes.begin(), bytes.end());
}

}  // namespace mapglue::test
