#include "mapglue/io/image.h"

#include <cpl_error.h>
#include <gdal.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/text.h"
#include "mapglue/geometry/homography.h"
#include "mapglue/io/image_from_mat.h"
#include "mapglue/io/pixel_conversion.h"

namespace fs = std::filesystem;

namespace mapglue {

using namespace pixels;  // StretchTo8Bit, FiniteMask, AlphaMask, BothValid, ToRgb

namespace {

void RegisterGdal() {
  static std::once_flag once;
  std::call_once(once, [] { GDALAllRegister(); });
}

// Silences GDAL's printing for a scope; the last message is still available via CPLGetLastErrorMsg.
class QuietGdal {
 public:
  QuietGdal() {
    CPLPushErrorHandler(CPLQuietErrorHandler);
    CPLErrorReset();
  }
  ~QuietGdal() { CPLPopErrorHandler(); }
  QuietGdal(const QuietGdal&) = delete;
  QuietGdal& operator=(const QuietGdal&) = delete;
};

std::string GdalMessage() {
  const char* msg = CPLGetLastErrorMsg();
  return (msg && *msg) ? std::string(" (") + msg + ")" : std::string();
}

class GdalDataset {
 public:
  explicit GdalDataset(GDALDatasetH handle) : handle_(handle) {}
  ~GdalDataset() {
    if (handle_) GDALClose(handle_);
  }
  GdalDataset(const GdalDataset&) = delete;
  GdalDataset& operator=(const GdalDataset&) = delete;
  GDALDatasetH get() const { return handle_; }

 private:
  GDALDatasetH handle_;
};

std::string RectString(const cv::Rect& r) {
  return detail::Concat("[x ", r.x, ", y ", r.y, ", ", r.width, " x ", r.height, "]");
}

// The size after scaling down so the longer side is at most max_side (0: no limit).
cv::Size ScaledSize(const cv::Size& size, int max_side) {
  const int longer = std::max(size.width, size.height);
  if (max_side <= 0 || longer <= max_side) return size;
  const double s = static_cast<double>(max_side) / longer;
  return {std::max(1, static_cast<int>(std::lround(size.width * s))),
          std::max(1, static_cast<int>(std::lround(size.height * s)))};
}

struct Probe {
  bool opened = false;  // false when GDAL cannot read the file
  cv::Size size;
  int bands = 0;
  GDALDataType type = GDT_Unknown;
  std::string driver;
  std::string message;  // GDAL's message when it could not open the file
};

bool SupportedType(GDALDataType t) {
  switch (t) {
    case GDT_Byte:
    case GDT_UInt16:
    case GDT_Int16:
    case GDT_UInt32:
    case GDT_Int32:
    case GDT_Float32:
    case GDT_Float64: return true;
    default: return false;
  }
}

// Which pixels of `region` (read at `out_size`) hold data, from GDAL's mask of each band read
// (bands 1-3, or band 1): its nodata value, its mask band or the alpha band. A pixel is nodata
// only when every band read says so (an RGB nodata value 0 0 0 leaves a pixel with one channel 0
// alone). Empty when GDAL reports every pixel valid.
cv::Mat ReadGdalValidity(GDALDatasetH ds, int bands_read, const cv::Rect& region, const cv::Size& out_size,
                         const std::string& path) {
  cv::Mat valid;
  for (int b = 1; b <= bands_read; ++b) {
    GDALRasterBandH band = GDALGetRasterBand(ds, b);
    const int flags = GDALGetMaskFlags(band);
    if (flags & GMF_ALL_VALID) return cv::Mat();
    cv::Mat mask(out_size, CV_8UC1);
    GDALRasterIOExtraArg extra;
    INIT_RASTERIO_EXTRA_ARG(extra);
    extra.eResampleAlg = GRIORA_NearestNeighbour;  // a mask must not be averaged
    const CPLErr err = GDALRasterIOEx(GDALGetMaskBand(band), GF_Read, region.x, region.y, region.width,
                                      region.height, mask.data, out_size.width, out_size.height, GDT_Byte, 1,
                                      static_cast<GSpacing>(mask.step[0]), &extra);
    if (err != CE_None) Fail(path, ": cannot read the nodata mask of band ", b, GdalMessage());
    cv::Mat band_valid;
    cv::compare(mask, 0, band_valid, cv::CMP_GT);
    valid = valid.empty() ? band_valid : (valid | band_valid);
    if (flags & GMF_PER_DATASET) break;  // one mask (alpha or mask band) for all bands
  }
  return valid;
}

// Reads the raster with GDAL: only `region`, resampled directly to `out_size` (GDAL then uses
// overviews where present, so the full-resolution raster is never held in memory). Sets *valid
// to the pixels that hold data (ReadGdalValidity, and finite values of a float raster).
cv::Mat ReadWithGdal(GDALDatasetH ds, const Probe& probe, const cv::Rect& region, const cv::Size& out_size,
                     const std::string& path, cv::Mat* valid) {
  GDALRasterBandH first = GDALGetRasterBand(ds, 1);
  GDALColorTableH palette = probe.bands == 1 ? GDALGetRasterColorTable(first) : nullptr;
  int cv_depth = CV_32F;
  GDALDataType buffer_type = GDT_Float32;
  if (probe.type == GDT_Byte) {
    cv_depth = CV_8U;
    buffer_type = GDT_Byte;
  } else if (probe.type == GDT_UInt16) {
    cv_depth = CV_16U;
    buffer_type = GDT_UInt16;
  } else if (probe.type == GDT_Int16) {
    cv_depth = CV_16S;
    buffer_type = GDT_Int16;
  }
  // Gray (+ alpha) reads band 1; RGB and RGBA read bands 1-3.
  int band_list[3] = {1, 2, 3};
  const int channels = probe.bands >= 3 ? 3 : 1;
  cv::Mat buffer(out_size, CV_MAKETYPE(cv_depth, channels));
  const int element = static_cast<int>(buffer.elemSize1());
  GDALRasterIOExtraArg extra;
  INIT_RASTERIO_EXTRA_ARG(extra);
  // Averaging when reducing is what cv::INTER_AREA does; a palette must not be averaged.
  extra.eResampleAlg = palette ? GRIORA_NearestNeighbour : GRIORA_Average;
  const CPLErr err = GDALDatasetRasterIOEx(ds, GF_Read, region.x, region.y, region.width, region.height,
                                           buffer.data, out_size.width, out_size.height, buffer_type,
                                           channels, band_list, static_cast<GSpacing>(element) * channels,
                                           static_cast<GSpacing>(buffer.step[0]), element, &extra);
  if (err != CE_None) Fail(path, ": cannot read the pixels", GdalMessage());
  *valid = BothValid(ReadGdalValidity(ds, channels, region, out_size, path), FiniteMask(buffer));
  if (palette && probe.type == GDT_Byte) {
    cv::Mat lut(1, 256, CV_8UC3, cv::Scalar(0, 0, 0));
    const int entries = std::min(256, GDALGetColorEntryCount(palette));
    for (int i = 0; i < entries; ++i) {
      const GDALColorEntry* e = GDALGetColorEntry(palette, i);
      lut.at<cv::Vec3b>(0, i) = cv::Vec3b(cv::saturate_cast<uchar>(e->c1), cv::saturate_cast<uchar>(e->c2),
                                          cv::saturate_cast<uchar>(e->c3));
    }
    cv::Mat gray3;
    cv::cvtColor(buffer, gray3, cv::COLOR_GRAY2RGB);
    cv::Mat rgb;
    cv::LUT(gray3, lut, rgb);
    return rgb;
  }
  return StretchTo8Bit(ToRgb(buffer, false, path), *valid);
}

}  // namespace

cv::Mat Image::Gray() const {
  if (rgb.empty()) return cv::Mat();
  cv::Mat gray;
  cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
  return gray;
}

cv::Mat Image::Valid() const {
  return valid.empty() ? cv::Mat(rgb.size(), CV_8UC1, cv::Scalar(255)) : valid;
}

void LoadOptions::Check() const {
  Require(std::isfinite(max_pixels) && max_pixels > 0, "max_pixels must be > 0 (got ", max_pixels, ")");
  Require(max_side >= 0, "max_side must be >= 0 (0: no limit; got ", max_side, ")");
  if (window != cv::Rect()) {
    Require(window.x >= 0 && window.y >= 0 && window.width > 0 && window.height > 0, "window ",
            RectString(window), " must have x, y >= 0 and a positive width and height");
  }
}

std::string SniffImageFormat(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::string head(12, '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<size_t>(std::max<std::streamsize>(0, in.gcount())));
  auto starts = [&](const char* magic, size_t n, size_t at = 0) {
    return head.size() >= at + n && head.compare(at, n, magic, n) == 0;
  };
  if (starts("\xFF\xD8\xFF", 3)) return "jpeg";
  if (starts("\x89PNG\r\n\x1A\n", 8)) return "png";
  // Classic TIFF (42) and BigTIFF (43), little- and big-endian.
  if (starts("II*\0", 4) || starts("MM\0*", 4) || starts("II+\0", 4) || starts("MM\0+", 4)) return "tiff";
  if (starts("BM", 2)) return "bmp";
  if (starts("GIF87a", 6) || starts("GIF89a", 6)) return "gif";
  if (starts("RIFF", 4) && starts("WEBP", 4, 8)) return "webp";
  // A JP2 signature box, or a bare JPEG 2000 codestream.
  if (starts("\0\0\0\x0CjP  \r\n\x87\n", 12) || starts("\xFF\x4F\xFF\x51", 4)) return "jp2";
  return "";
}

namespace {

// libjpeg decodes a truncated file with a warning and grey rows: refuse a JPEG without its
// end-of-image marker (FF D9) in its last 4 KiB (some cameras append data after it).
void RequireJpegEnd(const std::string& path, uintmax_t bytes) {
  std::ifstream in(path, std::ios::binary);
  const uintmax_t tail = std::min<uintmax_t>(bytes, 4096);
  in.seekg(static_cast<std::streamoff>(bytes - tail));
  std::string buffer(tail, '\0');
  in.read(buffer.data(), static_cast<std::streamsize>(tail));
  Require(static_cast<bool>(in) && buffer.find("\xFF\xD9") != std::string::npos, path,
          ": truncated or corrupt JPEG (no end-of-image marker)");
}

}  // namespace

Image LoadImage(const std::string& path, const LoadOptions& options) {
  options.Check();
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);
  if (!fs::exists(status)) Fail(path, ": no such file");
  if (fs::is_directory(status)) Fail(path, ": is a folder, not an image file");
  const auto bytes = fs::file_size(path, ec);
  if (ec) Fail(path, ": cannot read (", ec.message(), ")");
  if (bytes == 0) Fail(path, ": file is empty (0 bytes)");

  RegisterGdal();
  Probe probe;
  GdalDataset ds([&] {
    QuietGdal quiet;
    GDALDatasetH h = GDALOpenEx(path.c_str(), GDAL_OF_RASTER | GDAL_OF_READONLY, nullptr, nullptr, nullptr);
    if (!h) probe.message = GdalMessage();
    return h;
  }());
  // The format from the file's first bytes: its name may say otherwise.
  const std::string format = SniffImageFormat(path);
  const bool opencv_can = cv::haveImageReader(path);
  if (ds.get()) {
    probe.opened = true;
    probe.size = {GDALGetRasterXSize(ds.get()), GDALGetRasterYSize(ds.get())};
    probe.bands = GDALGetRasterCount(ds.get());
    if (probe.bands > 0) probe.type = GDALGetRasterDataType(GDALGetRasterBand(ds.get(), 1));
    GDALDriverH driver = GDALGetDatasetDriver(ds.get());
    if (driver) probe.driver = GDALGetDriverShortName(driver);
  } else if (!opencv_can) {
    Fail(path, ": cannot be decoded (not an image format GDAL or OpenCV can read)", probe.message);
  }

  const cv::Rect window = options.window;
  const bool has_window = window != cv::Rect();
  auto check_layout = [&](const cv::Size& size, int bands) {
    Require(size.width > 0 && size.height > 0, path, ": image has zero width or height (", size.width, " x ",
            size.height, ")");
    Require(bands >= 1 && bands <= 4, path, ": unsupported band count ", bands,
            " (supported: 1 gray, 2 gray + alpha, 3 RGB, 4 RGBA)");
    if (has_window) {
      Require((window & cv::Rect(cv::Point(), size)) == window, path, ": window ", RectString(window),
              " is outside the image (", size.width, " x ", size.height, ")");
    }
  };
  // The limit applies to the pixels decoded at full resolution: the window for GDAL reads, the
  // whole raster for formats OpenCV decodes whole.
  // In 64-bit floating point: a header may claim sizes whose int product overflows.
  auto check_pixels = [&](const cv::Size& size) {
    const double pixels = static_cast<double>(size.width) * static_cast<double>(size.height);
    Require(pixels <= options.max_pixels, path, ": image is too large (", size.width, " x ", size.height,
            " = ", pixels, " pixels to decode, more than max_pixels = ", options.max_pixels, ")");
  };

  const bool tiff = format == "tiff" || probe.driver == "GTiff";
  const bool use_gdal = probe.opened && (tiff || !opencv_can);
  Image image;
  image.source = path;
  if (use_gdal) {
    check_layout(probe.size, probe.bands);
    Require(SupportedType(probe.type), path, ": unsupported pixel type ", GDALGetDataTypeName(probe.type),
            " (supported: 8/16/32-bit integers, float32/64)");
    const cv::Rect region = has_window ? window : cv::Rect(cv::Point(), probe.size);
    check_pixels(region.size());
    const cv::Size out_size = ScaledSize(region.size(), options.max_side);
    {
      QuietGdal quiet;
      image.rgb = ReadWithGdal(ds.get(), probe, region, out_size, path, &image.valid);
    }
    image.original_size = probe.size;
    image.from_original = ResizeTransform(region.size(), out_size) * Translation(-region.x, -region.y);
    return image;
  }

  if (probe.opened) {
    check_layout(probe.size, probe.bands);
    check_pixels(probe.size);
  }
  cv::Mat decoded;
  try {
    decoded = cv::imread(path, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    Fail(path, ": cannot be decoded (", e.what(), ")");
  }
  if (decoded.empty()) Fail(path, ": cannot be decoded (corrupt or unsupported image)");
  // Without a GDAL probe the size is only known now.
  check_layout(decoded.size(), decoded.channels());
  check_pixels(decoded.size());
  if (format == "jpeg") RequireJpegEnd(path, bytes);
  image.original_size = decoded.size();
  if (has_window) {
    decoded = decoded(window);
    image.from_original = Translation(-window.x, -window.y);
  }
  image.valid = BothValid(AlphaMask(decoded), FiniteMask(decoded));
  image.rgb = StretchTo8Bit(ToRgb(decoded, true, path), image.valid);
  if (options.max_side > 0) image = ResizeToMaxSide(image, options.max_side);
  return image;
}

Image ImageFromRgb(const cv::Mat& rgb, const std::string& source) {
  Require(!rgb.empty() && rgb.type() == CV_8UC3, source.empty() ? "ImageFromRgb" : source,
          ": expected a non-empty 8-bit 3-channel (CV_8UC3) image");
  Image image;
  image.rgb = rgb;
  image.source = source;
  image.original_size = rgb.size();
  return image;
}

Image ImageFromMat(const cv::Mat& image, bool bgr_order, const std::string& source) {
  const std::string name = source.empty() ? "image" : source;
  Require(!image.empty(), name, ": image is empty (zero width or height)");
  const int depth = image.depth();
  Require(depth == CV_8U || depth == CV_16U || depth == CV_32F, name,
          ": unsupported pixel type (supported: 8-bit or 16-bit unsigned integers, 32-bit float)");
  Image out;
  out.valid = BothValid(AlphaMask(image), FiniteMask(image));
  out.rgb = StretchTo8Bit(ToRgb(image, bgr_order, name), out.valid);
  if (out.rgb.data == image.data) out.rgb = out.rgb.clone();  // own the pixels
  out.source = source;
  out.original_size = image.size();
  return out;
}

Image ResizeToMaxSide(const Image& image, int max_side, cv::Matx33d* scale) {
  Require(max_side >= 0, "ResizeToMaxSide: max_side must be >= 0 (0: no limit; got ", max_side, ")");
  const cv::Size to = ScaledSize(image.size(), max_side);
  if (to == image.size()) {
    if (scale) *scale = cv::Matx33d::eye();
    return image;
  }
  Image out = image;
  cv::resize(image.rgb, out.rgb, to, 0, 0, cv::INTER_AREA);
  if (!image.valid.empty()) cv::resize(image.valid, out.valid, to, 0, 0, cv::INTER_NEAREST_EXACT);
  const cv::Matx33d s = ResizeTransform(image.size(), to);
  out.from_original = s * image.from_original;
  if (scale) *scale = s;
  return out;
}

void SaveImage(const std::string& path, const cv::Mat& rgb_or_gray) {
  Require(!rgb_or_gray.empty(), path, ": cannot save an empty image");
  Require(rgb_or_gray.depth() == CV_8U && (rgb_or_gray.channels() == 1 || rgb_or_gray.channels() == 3), path,
          ": SaveImage expects an 8-bit gray or RGB image");
  cv::Mat bgr = rgb_or_gray;
  if (rgb_or_gray.channels() == 3) cv::cvtColor(rgb_or_gray, bgr, cv::COLOR_RGB2BGR);
  WriteAtomically(path, [&](const std::string& tmp) {
    bool ok = false;
    try {
      ok = cv::imwrite(tmp, bgr);
    } catch (const cv::Exception& e) {
      Fail(path, ": cannot write image (", e.what(), ")");
    }
    Require(ok, path, ": cannot write image (unsupported extension or write failed)");
  });
}

}  // namespace mapglue
