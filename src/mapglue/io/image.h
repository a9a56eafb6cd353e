// Image loading: PNG/JPEG/TIFF/GeoTIFF, 8 or 16 bit, 1/3/4 channels.
#pragma once

#include <opencv2/core.hpp>
#include <string>

namespace mapglue {

// An image ready for feature extraction.
struct Image {
  cv::Mat rgb;            // CV_8UC3, RGB channel order (alpha dropped, gray replicated)
  // Which pixels hold data: CV_8UC1 of rgb's size, 255 for data and 0 for nodata (an alpha of 0,
  // a GDAL nodata value, mask band or alpha band, a non-finite float). Empty when every pixel holds
  // data. Code that makes a new image from `rgb` (a warp, a crop) should carry it along.
  cv::Mat valid;
  std::string source;     // the file it came from ("" for generated images)
  cv::Size original_size; // size of the file's raster before any resize or window
  // Maps pixels of the file (0-based, pixel centres) to pixels of `rgb`: a window offset and/or
  // a resize. Identity when the file was read whole at full size.
  cv::Matx33d from_original = cv::Matx33d::eye();

  int width() const { return rgb.cols; }
  int height() const { return rgb.rows; }
  cv::Size size() const { return rgb.size(); }
  // Gray (0.299 R + 0.587 G + 0.114 B), CV_8UC1.
  cv::Mat Gray() const;
  // `valid`, or an all-255 mask of rgb's size when it is empty.
  cv::Mat Valid() const;
};

struct LoadOptions {
  // Images with more pixels than this are refused (a clear error rather than an out-of-memory).
  // Counted before decoding: the window (or whole raster) for GDAL-read files (TIFF/GeoTIFF), the
  // whole raster for PNG/JPEG, which are always decoded whole.
  double max_pixels = 1.0e9;
  // When > 0, the image is scaled down (never up) so its longer side is at most this; GeoTIFFs are
  // read directly at the reduced size (overviews when present), without the full raster in memory.
  int max_side = 0;
  // When non-empty, only this window (in file pixels) is read.
  cv::Rect window;
  void Check() const;
};

// Loads `path`. The format is decided by the file's first bytes, not by its name (a PNG named
// .jpg is read as a PNG). Throws Error naming the file when it is missing, unreadable, empty, of
// an unsupported layout, a JPEG without its end-of-image marker (truncated), or larger than
// `options.max_pixels`. Nodata (alpha 0, GDAL nodata value / mask / alpha band, NaN) is marked
// in Image::valid.
// 16-bit and floating-point rasters are stretched to 8 bit between their 0.5 % and 99.5 %
// percentiles (per image, all bands together, nodata left out), which keeps remote-sensing data
// with 10-12 significant bits visible.
Image LoadImage(const std::string& path, const LoadOptions& options = {});

// Wraps an in-memory RGB (CV_8UC3) image.
Image ImageFromRgb(const cv::Mat& rgb, const std::string& source = "");

// Resizes so the longer side is at most `max_side` (never enlarges); updates from_original and
// resizes `valid` (nearest neighbour).
// Returns the resize transform S (new pixels from old pixels) via `scale` when non-null.
Image ResizeToMaxSide(const Image& image, int max_side, cv::Matx33d* scale = nullptr);

// The format of the file at `path` from its first bytes (its magic number): "jpeg", "png",
// "tiff" (classic or BigTIFF), "bmp", "gif", "webp", "jp2", or "" when none of these or unreadable.
std::string SniffImageFormat(const std::string& path);

// Writes an 8-bit RGB or gray image (format from the extension) atomically.
void SaveImage(const std::string& path, const cv::Mat& rgb_or_gray);

}  // namespace mapglue
