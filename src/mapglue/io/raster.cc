#include "mapglue/io/raster.h"

#include <cpl_error.h>
#include <gdal.h>
#include <gdal_alg.h>

#include <algorithm>
#include <filesystem>

#include "mapglue/core/error.h"
#include "mapglue/core/text.h"
#include "mapglue/io/image.h"

namespace mapglue {

std::vector<double> ReadGeotransform(const std::string& path) {
  GDALAllRegister();
  CPLPushErrorHandler(CPLQuietErrorHandler);
  GDALDatasetH ds = GDALOpen(path.c_str(), GA_ReadOnly);
  std::vector<double> gt(6, 0.0);
  bool ok = ds && GDALGetGeoTransform(ds, gt.data()) == CE_None;
  if (ds) GDALClose(ds);
  CPLPopErrorHandler();
  if (!ok) gt.clear();
  return gt;
}

cv::Point2d Georeference::ToMap(const cv::Point2d& pixel) const {
  Require(valid(), "ToMap: no geotransform");
  const double c = pixel.x + 0.5, r = pixel.y + 0.5;  // GDAL's pixel corners
  const auto& g = geotransform;
  return {g[0] + c * g[1] + r * g[2], g[3] + c * g[4] + r * g[5]};
}

cv::Point2d Georeference::ToPixel(const cv::Point2d& map) const {
  std::vector<double> inv;
  Require(valid() && InvertGeotransform(geotransform, &inv), "ToPixel: the geotransform is not invertible");
  return {inv[0] + map.x * inv[1] + map.y * inv[2] - 0.5, inv[3] + map.x * inv[4] + map.y * inv[5] - 0.5};
}

Georeference ReadGeoreference(const std::string& path) {
  Georeference g;
  g.geotransform = ReadGeotransform(path);
  if (!g.valid()) return g;
  GDALAllRegister();
  CPLPushErrorHandler(CPLQuietErrorHandler);
  GDALDatasetH ds = GDALOpen(path.c_str(), GA_ReadOnly);
  if (ds) {
    const char* wkt = GDALGetProjectionRef(ds);
    if (wkt) g.wkt = wkt;
    GDALClose(ds);
  }
  CPLPopErrorHandler();
  return g;
}

std::vector<cv::Point2d> PixelsThroughGeoreference(const std::string& from, const std::string& to,
                                                   const std::vector<cv::Point2d>& pixels) {
  if (!ReadGeoreference(from).valid() || !ReadGeoreference(to).valid()) return {};
  GDALAllRegister();
  CPLPushErrorHandler(CPLQuietErrorHandler);
  GDALDatasetH a = GDALOpen(from.c_str(), GA_ReadOnly), b = GDALOpen(to.c_str(), GA_ReadOnly);
  void* transformer = a && b ? GDALCreateGenImgProjTransformer2(a, b, nullptr) : nullptr;
  std::vector<cv::Point2d> out;
  if (transformer) {
    const int n = static_cast<int>(pixels.size());
    std::vector<double> x(n), y(n), z(n, 0.0);
    std::vector<int> ok(n, 0);
    for (int i = 0; i < n; ++i) {
      x[i] = pixels[i].x + 0.5;
      y[i] = pixels[i].y + 0.5;
    }
    GDALGenImgProjTransform(transformer, FALSE, n, x.data(), y.data(), z.data(), ok.data());
    if (std::all_of(ok.begin(), ok.end(), [](int v) { return v != 0; }))
      for (int i = 0; i < n; ++i) out.emplace_back(x[i] - 0.5, y[i] - 0.5);
    GDALDestroyGenImgProjTransformer(transformer);
  }
  if (a) GDALClose(a);
  if (b) GDALClose(b);
  CPLPopErrorHandler();
  return out;
}

void LimitGdalCache(int64_t bytes) {
  Require(bytes > 0, "LimitGdalCache: bytes must be > 0");
  GDALSetCacheMax64(bytes);
}

bool InvertGeotransform(const std::vector<double>& geotransform, std::vector<double>* inverse) {
  Require(geotransform.size() == 6, "a geotransform has 6 numbers, got ", geotransform.size());
  std::vector<double> gt = geotransform;
  inverse->assign(6, 0.0);
  return GDALInvGeoTransform(gt.data(), inverse->data()) != 0;
}

cv::Size RasterSize(const std::string& path) {
  GDALAllRegister();
  CPLPushErrorHandler(CPLQuietErrorHandler);
  GDALDatasetH ds = GDALOpen(path.c_str(), GA_ReadOnly);
  cv::Size size;
  if (ds) size = {GDALGetRasterXSize(ds), GDALGetRasterYSize(ds)};
  if (ds) GDALClose(ds);
  CPLPopErrorHandler();
  Require(ds != nullptr, path, ": cannot open the image");
  return size;
}

RasterReader::RasterReader(const std::string& path) : path_(path) {
  const std::string ext = ToLower(std::filesystem::path(path).extension().string());
  const bool gdal_windows = ext == ".tif" || ext == ".tiff" || ext == ".vrt" || ext == ".img";
  if (gdal_windows) {
    LoadOptions probe;
    probe.window = {0, 0, 1, 1};
    size_ = LoadImage(path, probe).original_size;
  } else {
    LoadOptions whole;
    whole.max_pixels = 1.0e10;
    const Image image = LoadImage(path, whole);
    whole_ = image.rgb;
    size_ = image.size();
  }
}

RasterReader::~RasterReader() = default;

cv::Mat RasterReader::Read(const cv::Rect& window) const {
  Require(window.width > 0 && window.height > 0 && (window & cv::Rect(cv::Point(), size_)) == window, path_,
          ": window [", window.x, ", ", window.y, ", ", window.width, " x ", window.height, "] is outside the image (",
          size_.width, " x ", size_.height, ")");
  if (!whole_.empty()) return whole_(window).clone();
  LoadOptions options;
  options.window = window;
  return LoadImage(path_, options).rgb;
}

}  // namespace mapglue
