// Queries and windowed reads of rasters too large to load whole (GDAL behind a GDAL-free header).
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace mapglue {

// The GDAL geotransform of a raster (6 numbers), or empty when it has none (or GDAL cannot read it).
// GDAL order: the world position of pixel corner (col, row) is gt[0] + col gt[1] + row gt[2],
// gt[3] + col gt[4] + row gt[5].
std::vector<double> ReadGeotransform(const std::string& path);

// The inverse of a geotransform (world position -> pixel corner), or false when it is not invertible.
bool InvertGeotransform(const std::vector<double>& geotransform, std::vector<double>* inverse);

// Where a raster lies: its geotransform (GDAL order, empty without one) and its CRS as WKT ("" when
// unknown). GDAL reads GeoTIFF tags and world files beside PNG/JPEG/TIFF (.pgw, .jgw, .tfw, .wld).
struct Georeference {
  std::vector<double> geotransform;
  std::string wkt;
  bool valid() const { return geotransform.size() == 6; }
  // Pixel (0-based, pixel centres) -> map coordinates, and back.
  cv::Point2d ToMap(const cv::Point2d& pixel) const;
  cv::Point2d ToPixel(const cv::Point2d& map) const;
};
Georeference ReadGeoreference(const std::string& path);

// Maps pixels of `from` (0-based, pixel centres) to pixels of `to` through both rasters'
// georeferencing, reprojecting when their CRSs differ (GDAL's GenImgProj transformer). Empty when
// either has no geotransform or a point cannot be transformed.
std::vector<cv::Point2d> PixelsThroughGeoreference(const std::string& from, const std::string& to,
                                                   const std::vector<cv::Point2d>& pixels);

// Limits GDAL's block cache (bytes), which otherwise grows to 5 % of the machine's memory when
// large rasters are read by windows.
void LimitGdalCache(int64_t bytes);

// The pixel size of a raster without decoding it (GDAL); throws Error when GDAL cannot open it.
cv::Size RasterSize(const std::string& path);

// Windows of a large raster. GeoTIFF / TIFF (and anything only GDAL reads) are read window by
// window through GDAL and never held whole; PNG/JPEG/BMP cannot be read by windows, so they are
// decoded once and kept (use GeoTIFF for inputs that do not fit in memory).
class RasterReader {
 public:
  explicit RasterReader(const std::string& path);
  ~RasterReader();
  RasterReader(const RasterReader&) = delete;
  RasterReader& operator=(const RasterReader&) = delete;
  const std::string& path() const { return path_; }
  cv::Size size() const { return size_; }
  bool windowed() const { return whole_.empty(); }
  // The window as RGB (CV_8UC3). Throws Error when it is not inside the raster.
  cv::Mat Read(const cv::Rect& window) const;

 private:
  std::string path_;
  cv::Size size_;
  cv::Mat whole_;  // decoded raster when the format has no windowed reads
};

}  // namespace mapglue
