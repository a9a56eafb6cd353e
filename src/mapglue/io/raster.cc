#include "mapglue/io/raster.h"

#include <cpl_error.h>
#include <gdal.h>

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
