#include "mapglue/io/image.h"

#include <cpl_string.h>
#include <gdal.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/geometry/homography.h"
#include "mapglue/io/image_from_mat.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace mapglue {
namespace {

// Writes a GeoTIFF whose bands are the single-channel matrices `bands` (all the same size and type).
void WriteGeoTiff(const std::string& path, const std::vector<cv::Mat>& bands, GDALDataType type,
                  bool overviews = false) {
  GDALAllRegister();
  GDALDriverH driver = GDALGetDriverByName("GTiff");
  ASSERT_NE(driver, nullptr);
  const cv::Size size = bands.at(0).size();
  GDALDatasetH ds = GDALCreate(driver, path.c_str(), size.width, size.height, static_cast<int>(bands.size()),
                               type, nullptr);
  ASSERT_NE(ds, nullptr);
  double transform[6] = {500000.0, 2.0, 0.0, 4200000.0, 0.0, -2.0};
  ASSERT_EQ(GDALSetGeoTransform(ds, transform), CE_None);
  for (size_t b = 0; b < bands.size(); ++b) {
    cv::Mat band = bands[b].isContinuous() ? bands[b] : bands[b].clone();
    ASSERT_EQ(GDALRasterIO(GDALGetRasterBand(ds, static_cast<int>(b) + 1), GF_Write, 0, 0, size.width,
                           size.height, band.data, size.width, size.height, type, 0, 0),
              CE_None);
  }
  if (overviews) {
    int levels[2] = {2, 4};
    ASSERT_EQ(GDALBuildOverviews(ds, "AVERAGE", 2, levels, 0, nullptr, nullptr, nullptr), CE_None);
  }
  GDALClose(ds);
}

void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out << bytes;
}

// Expects LoadImage to throw an Error naming the file; returns the message.
std::string ExpectLoadError(const std::string& path, const LoadOptions& options = {}) {
  try {
    LoadImage(path, options);
    ADD_FAILURE() << "no error for " << path;
    return "";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(fs::path(path).filename().string()), std::string::npos) << msg;
    return msg;
  }
}

void ExpectMatxNear(const cv::Matx33d& a, const cv::Matx33d& b) {
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(a.val[i], b.val[i], 1e-12) << "entry " << i;
}

cv::Mat Pattern8(const cv::Size& size) {
  cv::Mat m(size, CV_8UC1);
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) m.at<uchar>(y, x) = static_cast<uchar>((x * 7 + y * 13) % 256);
  }
  return m;
}

// `path` (a file of `pattern`) loaded with options.window set: the window's size and pixels, the
// file's size, and from_original the translation to the window's corner.
Image LoadWindow(const std::string& path, const cv::Mat& pattern, const LoadOptions& options) {
  const Image img = LoadImage(path, options);
  EXPECT_EQ(img.size(), options.window.size());
  EXPECT_EQ(img.original_size, pattern.size());
  EXPECT_EQ(cv::norm(img.Gray(), pattern(options.window), cv::NORM_INF), 0);
  ExpectMatxNear(img.from_original, Translation(-options.window.x, -options.window.y));
  return img;
}

TEST(ImageLoad, PngGrayRgbRgba) {
  const std::string dir = test::TempDir("image-png");
  // Gray.
  const cv::Mat gray = Pattern8({32, 24});
  ASSERT_TRUE(cv::imwrite(dir + "/gray.png", gray));
  const Image g = LoadImage(dir + "/gray.png");
  ASSERT_EQ(g.rgb.type(), CV_8UC3);
  EXPECT_EQ(g.size(), cv::Size(32, 24));
  EXPECT_EQ(g.original_size, cv::Size(32, 24));
  EXPECT_EQ(g.source, dir + "/gray.png");
  ExpectMatxNear(g.from_original, cv::Matx33d::eye());
  EXPECT_EQ(g.rgb.at<cv::Vec3b>(5, 9),
            cv::Vec3b(gray.at<uchar>(5, 9), gray.at<uchar>(5, 9), gray.at<uchar>(5, 9)));
  EXPECT_EQ(cv::norm(g.Gray(), gray, cv::NORM_INF), 0);

  // Pure red, written by OpenCV as BGR (0, 0, 255).
  ASSERT_TRUE(cv::imwrite(dir + "/red.png", cv::Mat(10, 12, CV_8UC3, cv::Scalar(0, 0, 255))));
  const Image r = LoadImage(dir + "/red.png");
  EXPECT_EQ(r.rgb.at<cv::Vec3b>(3, 4), cv::Vec3b(255, 0, 0));
  EXPECT_EQ(r.Gray().at<uchar>(0, 0), 76);  // 0.299 * 255

  // RGBA: alpha is dropped, colour order kept.
  ASSERT_TRUE(cv::imwrite(dir + "/rgba.png", cv::Mat(6, 5, CV_8UC4, cv::Scalar(10, 20, 30, 40))));
  const Image a = LoadImage(dir + "/rgba.png");
  EXPECT_EQ(a.rgb.at<cv::Vec3b>(2, 2), cv::Vec3b(30, 20, 10));
}

TEST(ImageLoad, Png16BitIsStretched) {
  const std::string dir = test::TempDir("image-png16");
  cv::Mat m(100, 100, CV_16UC1);
  for (int i = 0; i < 10000; ++i) m.at<uint16_t>(i / 100, i % 100) = static_cast<uint16_t>(1000 + i);
  ASSERT_TRUE(cv::imwrite(dir + "/g16.png", m));
  const Image img = LoadImage(dir + "/g16.png");
  // Percentiles by rank over 10000 values: rank 50 -> 1050 and rank 9949 -> 10949.
  const double lo = 1050, hi = 10949;
  auto expected = [&](int i) { return cv::saturate_cast<uchar>((1000 + i - lo) * 255.0 / (hi - lo)); };
  for (int i : {0, 50, 51, 2500, 5000, 7777, 9949, 9999}) {
    EXPECT_NEAR(img.rgb.at<cv::Vec3b>(i / 100, i % 100)[0], expected(i), 1) << i;
  }
  EXPECT_EQ(img.rgb.at<cv::Vec3b>(0, 0)[0], 0);
  EXPECT_EQ(img.rgb.at<cv::Vec3b>(99, 99)[0], 255);
}

TEST(ImageLoad, JpegAndOpenCvTiff) {
  const std::string dir = test::TempDir("image-jpeg");
  ASSERT_TRUE(cv::imwrite(dir + "/red.jpg", cv::Mat(16, 16, CV_8UC3, cv::Scalar(0, 0, 255)),
                          {cv::IMWRITE_JPEG_QUALITY, 100}));
  const Image j = LoadImage(dir + "/red.jpg");
  const cv::Vec3b p = j.rgb.at<cv::Vec3b>(8, 8);
  EXPECT_GE(p[0], 250);
  EXPECT_LE(p[1], 5);
  EXPECT_LE(p[2], 5);

  // TIFFs written by OpenCV (read back through GDAL).
  ASSERT_TRUE(cv::imwrite(dir + "/red.tif", cv::Mat(8, 9, CV_8UC3, cv::Scalar(0, 0, 255))));
  const Image t = LoadImage(dir + "/red.tif");
  EXPECT_EQ(t.size(), cv::Size(9, 8));
  EXPECT_EQ(t.rgb.at<cv::Vec3b>(4, 4), cv::Vec3b(255, 0, 0));
  cv::Mat m16(10, 10, CV_16UC3, cv::Scalar(0, 0, 0));
  m16(cv::Rect(0, 0, 10, 5)).setTo(cv::Scalar(100, 2000, 40000));  // BGR
  ASSERT_TRUE(cv::imwrite(dir + "/rgb16.tif", m16));
  const Image t16 = LoadImage(dir + "/rgb16.tif");
  // All bands together: 150 zeros, 50 each of 100, 2000, 40000 -> 0.5 % is 0, 99.5 % is 40000.
  const double s = 255.0 / 40000.0;
  EXPECT_EQ(t16.rgb.at<cv::Vec3b>(1, 1),
            cv::Vec3b(255, cv::saturate_cast<uchar>(2000 * s), cv::saturate_cast<uchar>(100 * s)));
  EXPECT_EQ(t16.rgb.at<cv::Vec3b>(8, 8), cv::Vec3b(0, 0, 0));
}

TEST(ImageLoad, GeoTiff16BitOneBand) {
  const std::string dir = test::TempDir("image-geotiff16");
  cv::Mat m(100, 100, CV_16UC1);
  for (int i = 0; i < 10000; ++i) m.at<uint16_t>(i / 100, i % 100) = static_cast<uint16_t>(1000 + i);
  WriteGeoTiff(dir + "/dem.tif", {m}, GDT_UInt16);
  const Image img = LoadImage(dir + "/dem.tif");
  ASSERT_EQ(img.rgb.type(), CV_8UC3);
  EXPECT_EQ(img.size(), cv::Size(100, 100));
  const double lo = 1050, hi = 10949;
  for (int i : {0, 50, 1234, 5000, 9949, 9999}) {
    const cv::Vec3b p = img.rgb.at<cv::Vec3b>(i / 100, i % 100);
    EXPECT_NEAR(p[0], cv::saturate_cast<uchar>((1000 + i - lo) * 255.0 / (hi - lo)), 1) << i;
    EXPECT_EQ(p[0], p[1]);
    EXPECT_EQ(p[0], p[2]);
  }
}

TEST(ImageLoad, GeoTiffFloat32WithNaN) {
  const std::string dir = test::TempDir("image-geotiff-f32");
  cv::Mat m(100, 100, CV_32FC1);
  for (int i = 0; i < 10000; ++i) m.at<float>(i / 100, i % 100) = -5.0f + 0.01f * static_cast<float>(i);
  m.at<float>(0, 1) = std::numeric_limits<float>::quiet_NaN();
  WriteGeoTiff(dir + "/f.tif", {m}, GDT_Float32);
  const Image img = LoadImage(dir + "/f.tif");
  EXPECT_EQ(img.rgb.at<cv::Vec3b>(0, 0)[0], 0);
  EXPECT_EQ(img.rgb.at<cv::Vec3b>(99, 99)[0], 255);
  EXPECT_NEAR(img.rgb.at<cv::Vec3b>(50, 0)[0], 128, 2);
}

TEST(ImageLoad, GeoTiffFourAndTwoBands) {
  const std::string dir = test::TempDir("image-geotiff4");
  const cv::Size size(20, 10);
  WriteGeoTiff(dir + "/rgba.tif",
               {cv::Mat(size, CV_8UC1, cv::Scalar(200)), cv::Mat(size, CV_8UC1, cv::Scalar(100)),
                cv::Mat(size, CV_8UC1, cv::Scalar(50)), cv::Mat(size, CV_8UC1, cv::Scalar(255))},
               GDT_Byte);
  const Image img = LoadImage(dir + "/rgba.tif");
  EXPECT_EQ(img.size(), size);
  EXPECT_EQ(img.rgb.at<cv::Vec3b>(5, 5), cv::Vec3b(200, 100, 50));

  WriteGeoTiff(dir + "/ga.tif", {Pattern8(size), cv::Mat(size, CV_8UC1, cv::Scalar(255))}, GDT_Byte);
  const Image ga = LoadImage(dir + "/ga.tif");
  EXPECT_EQ(cv::norm(ga.Gray(), Pattern8(size), cv::NORM_INF), 0);
}

TEST(ImageLoad, GeoTiffWindow) {
  const std::string dir = test::TempDir("image-geotiff-window");
  const cv::Mat pattern = Pattern8({120, 90});
  WriteGeoTiff(dir + "/big.tif", {pattern}, GDT_Byte);
  LoadOptions options;
  options.window = cv::Rect(10, 20, 30, 40);
  const Image img = LoadWindow(dir + "/big.tif", pattern, options);
  const cv::Point2d p = Project(img.from_original, {10, 20});
  EXPECT_NEAR(p.x, 0, 1e-12);
  EXPECT_NEAR(p.y, 0, 1e-12);
}

TEST(ImageLoad, GeoTiffMaxSide) {
  const std::string dir = test::TempDir("image-geotiff-maxside");
  // 4 x 4 blocks of constant value, so averaging by 4 is exact.
  cv::Mat m(100, 200, CV_8UC1);
  for (int y = 0; y < m.rows; ++y) {
    for (int x = 0; x < m.cols; ++x) m.at<uchar>(y, x) = static_cast<uchar>((x / 4) * 5 + (y / 4));
  }
  for (bool overviews : {false, true}) {
    const std::string path = dir + (overviews ? "/ovr.tif" : "/plain.tif");
    WriteGeoTiff(path, {m}, GDT_Byte, overviews);
    LoadOptions options;
    options.max_side = 50;
    const Image img = LoadImage(path, options);
    EXPECT_EQ(img.size(), cv::Size(50, 25));
    EXPECT_EQ(img.original_size, cv::Size(200, 100));
    ExpectMatxNear(img.from_original, ResizeTransform(cv::Size(200, 100), cv::Size(50, 25)));
    for (const cv::Point& q : {cv::Point(0, 0), cv::Point(7, 3), cv::Point(49, 24)}) {
      EXPECT_EQ(img.rgb.at<cv::Vec3b>(q)[0], static_cast<uchar>(q.x * 5 + q.y))
          << q << (overviews ? " with overviews" : "");
    }

    // Window and max_side together: a translation then a resize.
    options.window = cv::Rect(40, 20, 100, 60);
    const Image w = LoadImage(path, options);
    EXPECT_EQ(w.size(), cv::Size(50, 30));
    ExpectMatxNear(w.from_original,
                   ResizeTransform(cv::Size(100, 60), cv::Size(50, 30)) * Translation(-40, -20));
  }
}

TEST(ImageLoad, PngWindowAndMaxSide) {
  const std::string dir = test::TempDir("image-png-window");
  const cv::Mat pattern = Pattern8({64, 48});
  ASSERT_TRUE(cv::imwrite(dir + "/p.png", pattern));
  LoadOptions options;
  options.window = cv::Rect(8, 4, 40, 20);
  LoadWindow(dir + "/p.png", pattern, options);

  options.max_side = 20;
  const Image s = LoadImage(dir + "/p.png", options);
  EXPECT_EQ(s.size(), cv::Size(20, 10));
  ExpectMatxNear(s.from_original, ResizeTransform(cv::Size(40, 20), cv::Size(20, 10)) * Translation(-8, -4));
  cv::Mat expected;
  cv::resize(pattern(options.window), expected, {20, 10}, 0, 0, cv::INTER_AREA);
  EXPECT_EQ(cv::norm(s.Gray(), expected, cv::NORM_INF), 0);
}

TEST(ImageLoad, ErrorsNameTheFile) {
  const std::string dir = test::TempDir("image-errors");
  EXPECT_NE(ExpectLoadError(dir + "/missing.png").find("no such file"), std::string::npos);
  fs::create_directories(dir + "/folder.png");
  EXPECT_NE(ExpectLoadError(dir + "/folder.png").find("folder"), std::string::npos);
  WriteBytes(dir + "/empty.png", "");
  EXPECT_NE(ExpectLoadError(dir + "/empty.png").find("empty"), std::string::npos);
  WriteBytes(dir + "/garbage.png", "this is not an image at all, just some text");
  EXPECT_NE(ExpectLoadError(dir + "/garbage.png").find("cannot be decoded"), std::string::npos);

  // A PNG cut short after its header: the probe succeeds, decoding fails.
  ASSERT_TRUE(cv::imwrite(dir + "/full.png", Pattern8({64, 64})));
  const std::vector<char> png = ReadFileBytes(dir + "/full.png");
  WriteBytes(dir + "/cut.png", std::string(png.data(), 60));
  EXPECT_NE(ExpectLoadError(dir + "/cut.png").find("cannot be decoded"), std::string::npos);

  // A raster with zero width (a VRT is the one format that lets us say so).
  WriteBytes(dir + "/zero.vrt",
             R"(<VRTDataset rasterXSize="0" rasterYSize="5">)"
             R"(<VRTRasterBand dataType="Byte" band="1"/></VRTDataset>)");
  EXPECT_NE(ExpectLoadError(dir + "/zero.vrt").find("0 x 5"), std::string::npos);

  const cv::Size size(8, 8);
  std::vector<cv::Mat> five(5, cv::Mat(size, CV_8UC1, cv::Scalar(1)));
  WriteGeoTiff(dir + "/five.tif", five, GDT_Byte);
  EXPECT_NE(ExpectLoadError(dir + "/five.tif").find("band count 5"), std::string::npos);

  ASSERT_TRUE(cv::imwrite(dir + "/big.png", Pattern8({20, 20})));
  ASSERT_TRUE(cv::imwrite(dir + "/big.tif", Pattern8({20, 20})));
  LoadOptions small;
  small.max_pixels = 100;
  EXPECT_NE(ExpectLoadError(dir + "/big.png", small).find("too large"), std::string::npos);
  EXPECT_NE(ExpectLoadError(dir + "/big.tif", small).find("too large"), std::string::npos);
  small.window = cv::Rect(0, 0, 10, 10);  // a window within the limit is fine for GDAL reads
  EXPECT_EQ(LoadImage(dir + "/big.tif", small).size(), cv::Size(10, 10));

  LoadOptions outside;
  outside.window = cv::Rect(15, 15, 10, 10);
  EXPECT_NE(ExpectLoadError(dir + "/big.png", outside).find("outside"), std::string::npos);
  EXPECT_NE(ExpectLoadError(dir + "/big.tif", outside).find("outside"), std::string::npos);
}

// The bytes of an 80 x 64 JPEG of uniform noise.
std::string NoiseJpeg() {
  cv::Mat img(64, 80, CV_8UC3);
  cv::randu(img, 0, 255);
  std::vector<uchar> jpeg;
  cv::imencode(".jpg", img, jpeg);
  return std::string(jpeg.begin(), jpeg.end());
}

TEST(ImageLoad, TruncatedJpegIsRefused) {
  const std::string dir = test::TempDir("image-jpeg-cut");
  const std::string jpeg = NoiseJpeg();
  const std::string whole = dir + "/whole.jpg", cut = dir + "/cut.jpg";
  WriteBytes(whole, jpeg);
  WriteBytes(cut, jpeg.substr(0, jpeg.size() / 2));
  EXPECT_EQ(LoadImage(whole).size(), cv::Size(80, 64));
  try {
    LoadImage(cut);
    ADD_FAILURE() << "a JPEG cut at half was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(cut), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("truncated"), std::string::npos) << e.what();
  }
}

TEST(ImageLoad, FormatIsReadFromTheBytesNotTheName) {
  const std::string dir = test::TempDir("image-format");
  cv::Mat rgb(48, 64, CV_8UC3);
  cv::randu(rgb, 0, 255);
  auto encoded = [&](const std::string& ext) {
    std::vector<uchar> bytes;
    EXPECT_TRUE(cv::imencode(ext, rgb, bytes));
    return std::string(bytes.begin(), bytes.end());
  };
  // A PNG named .jpg (and one named .tif) loads as the PNG it is, pixel for pixel.
  for (const std::string name : {"png.jpg", "png.tif"}) {
    WriteBytes(dir + "/" + name, encoded(".png"));
    EXPECT_EQ(SniffImageFormat(dir + "/" + name), "png");
    const Image image = LoadImage(dir + "/" + name);
    cv::Mat expected;
    cv::cvtColor(rgb, expected, cv::COLOR_BGR2RGB);
    EXPECT_EQ(cv::norm(image.rgb, expected, cv::NORM_INF), 0) << name;
  }
  // A JPEG named .png and a TIFF named .jpg load too.
  WriteBytes(dir + "/jpeg.png", encoded(".jpg"));
  EXPECT_EQ(SniffImageFormat(dir + "/jpeg.png"), "jpeg");
  EXPECT_EQ(LoadImage(dir + "/jpeg.png").size(), cv::Size(64, 48));
  WriteBytes(dir + "/tiff.jpg", encoded(".tif"));
  EXPECT_EQ(SniffImageFormat(dir + "/tiff.jpg"), "tiff");
  EXPECT_EQ(LoadImage(dir + "/tiff.jpg").size(), cv::Size(64, 48));
  WriteBytes(dir + "/bmp.jpg", encoded(".bmp"));
  EXPECT_EQ(SniffImageFormat(dir + "/bmp.jpg"), "bmp");
  EXPECT_EQ(LoadImage(dir + "/bmp.jpg").size(), cv::Size(64, 48));
  // The other signatures, and files that are none of them.
  const std::vector<std::pair<std::string, std::string>> heads = {
      {std::string("MM\0*", 4), "tiff"},          {std::string("II+\0", 4), "tiff"},
      {"GIF89a", "gif"},                          {std::string("RIFF\x10\0\0\0WEBP", 12), "webp"},
      {std::string("\0\0\0\x0CjP  \r\n\x87\n", 12), "jp2"}, {"\xFF\x4F\xFF\x51", "jp2"},
      {"text, not an image", ""},                 {"", ""}};
  for (const auto& [bytes, format] : heads) {
    WriteBytes(dir + "/head", bytes);
    EXPECT_EQ(SniffImageFormat(dir + "/head"), format) << format;
  }
  EXPECT_EQ(SniffImageFormat(dir + "/missing"), "");
}

TEST(ImageLoad, TruncatedJpegIsRefusedWhateverItsName) {
  const std::string dir = test::TempDir("image-jpeg-cut-named");
  const std::string jpeg = NoiseJpeg();
  for (const std::string name : {"cut.jpg", "cut.png", "cut.tif"}) {
    const std::string path = dir + "/" + name;
    WriteBytes(path, jpeg.substr(0, jpeg.size() / 2));
    const std::string msg = ExpectLoadError(path);  // names the file
    EXPECT_NE(msg.find(path), std::string::npos) << msg;
    EXPECT_NE(msg.find("truncated or corrupt JPEG"), std::string::npos) << msg;
  }
}

TEST(ImageLoad, AlphaZeroIsNodata) {
  const std::string dir = test::TempDir("image-alpha");
  cv::Mat bgra(40, 60, CV_8UC4, cv::Scalar(10, 20, 30, 255));
  const cv::Rect hole(20, 10, 16, 12);
  bgra(hole).setTo(cv::Scalar(0, 0, 0, 0));
  bgra.at<cv::Vec4b>(0, 0)[3] = 1;  // faint, still data
  ASSERT_TRUE(cv::imwrite(dir + "/a.png", bgra));
  const Image image = LoadImage(dir + "/a.png");
  ASSERT_EQ(image.valid.type(), CV_8UC1);
  ASSERT_EQ(image.valid.size(), image.size());
  EXPECT_EQ(cv::countNonZero(image.valid), 40 * 60 - hole.area());
  EXPECT_EQ(cv::countNonZero(image.valid(hole)), 0);
  EXPECT_EQ(image.valid.at<uchar>(0, 0), 255);
  EXPECT_EQ(cv::countNonZero(image.Valid()), cv::countNonZero(image.valid));

  // RGBA, 16 bit: the same; the stretch reads only the data.
  cv::Mat ga(40, 60, CV_16UC2, cv::Scalar(1000, 65535));
  ga(cv::Rect(0, 0, 60, 20)).setTo(cv::Scalar(3000, 65535));
  ga(hole).setTo(cv::Scalar(65535, 0));
  std::vector<cv::Mat> channels;
  cv::split(ga, channels);
  cv::Mat bgra16;
  cv::merge(std::vector<cv::Mat>{channels[0], channels[0], channels[0], channels[1]}, bgra16);
  ASSERT_TRUE(cv::imwrite(dir + "/a16.png", bgra16));
  const Image a16 = LoadImage(dir + "/a16.png");
  EXPECT_EQ(cv::countNonZero(a16.valid(hole)), 0);
  EXPECT_EQ(a16.rgb.at<cv::Vec3b>(39, 59)[0], 0);    // 1000: the data's low end
  EXPECT_EQ(a16.rgb.at<cv::Vec3b>(0, 59)[0], 255);   // 3000: its high end (the hole's 65535 left out)

  // A window and max_side carry the mask; an opaque image has none.
  LoadOptions options;
  options.window = cv::Rect(10, 0, 40, 40);
  options.max_side = 20;
  const Image small = LoadImage(dir + "/a.png", options);
  ASSERT_EQ(small.valid.size(), cv::Size(20, 20));
  EXPECT_EQ(small.valid.at<uchar>(8, 8), 0);     // file pixel (27, 17): the hole
  EXPECT_EQ(small.valid.at<uchar>(19, 0), 255);  // file pixel (11, 39)
  ASSERT_TRUE(cv::imwrite(dir + "/opaque.png", cv::Mat(8, 8, CV_8UC4, cv::Scalar(1, 2, 3, 255))));
  EXPECT_TRUE(LoadImage(dir + "/opaque.png").valid.empty());
  EXPECT_EQ(cv::countNonZero(LoadImage(dir + "/opaque.png").Valid()), 64);
  EXPECT_TRUE(LoadImage(dir + "/opaque.png").valid.empty());

  // In-memory images read alpha the same way.
  const Image from_mat = ImageFromMat(bgra, true);
  EXPECT_EQ(cv::countNonZero(from_mat.valid), 40 * 60 - hole.area());
}

TEST(ImageLoad, GeoTiffNodataValueMaskBandAndNaN) {
  const std::string dir = test::TempDir("image-geotiff-nodata");
  const cv::Size size(50, 40);
  const cv::Rect hole(10, 5, 20, 10);

  // A nodata value on each of three bands: a pixel is nodata only when all three are.
  std::vector<cv::Mat> bands(3);
  for (auto& b : bands) b = Pattern8(size) | 1;  // no zeros in the data
  for (auto& b : bands) b(hole).setTo(0);
  bands[0].at<uchar>(30, 40) = 0;  // one channel at the nodata value: still data
  WriteGeoTiff(dir + "/rgb.tif", bands, GDT_Byte);
  {
    GDALDatasetH ds = GDALOpen((dir + "/rgb.tif").c_str(), GA_Update);
    ASSERT_NE(ds, nullptr);
    for (int b = 1; b <= 3; ++b) GDALSetRasterNoDataValue(GDALGetRasterBand(ds, b), 0);
    GDALClose(ds);
  }
  const Image rgb = LoadImage(dir + "/rgb.tif");
  ASSERT_EQ(rgb.valid.size(), size);
  EXPECT_EQ(cv::countNonZero(rgb.valid), size.area() - hole.area());
  EXPECT_EQ(cv::countNonZero(rgb.valid(hole)), 0);
  EXPECT_EQ(rgb.valid.at<uchar>(30, 40), 255);

  // Int16 with nodata -9999: nodata, and left out of the stretch.
  cv::Mat dem(size, CV_16SC1);
  for (int y = 0; y < size.height; ++y)
    for (int x = 0; x < size.width; ++x) dem.at<int16_t>(y, x) = static_cast<int16_t>(100 + x);
  dem(hole).setTo(-9999);
  WriteGeoTiff(dir + "/dem.tif", {dem}, GDT_Int16);
  {
    GDALDatasetH ds = GDALOpen((dir + "/dem.tif").c_str(), GA_Update);
    GDALSetRasterNoDataValue(GDALGetRasterBand(ds, 1), -9999);
    GDALClose(ds);
  }
  const Image d = LoadImage(dir + "/dem.tif");
  EXPECT_EQ(cv::countNonZero(d.valid(hole)), 0);
  EXPECT_EQ(cv::countNonZero(d.valid), size.area() - hole.area());
  EXPECT_EQ(d.rgb.at<cv::Vec3b>(30, 0)[0], 0);     // 100, the data's low end
  EXPECT_EQ(d.rgb.at<cv::Vec3b>(30, 49)[0], 255);  // 149, its high end
  EXPECT_NEAR(d.rgb.at<cv::Vec3b>(30, 25)[0], 128, 4);

  // A mask band (per dataset), read at a reduced size.
  WriteGeoTiff(dir + "/masked.tif", {Pattern8(size)}, GDT_Byte);
  {
    GDALDatasetH ds = GDALOpen((dir + "/masked.tif").c_str(), GA_Update);
    ASSERT_EQ(GDALCreateDatasetMaskBand(ds, GMF_PER_DATASET), CE_None);
    cv::Mat mask(size, CV_8UC1, cv::Scalar(255));
    mask(hole).setTo(0);
    GDALRasterBandH m = GDALGetMaskBand(GDALGetRasterBand(ds, 1));
    ASSERT_EQ(GDALRasterIO(m, GF_Write, 0, 0, size.width, size.height, mask.data, size.width, size.height, GDT_Byte,
                           0, 0),
              CE_None);
    GDALClose(ds);
  }
  const Image masked = LoadImage(dir + "/masked.tif");
  EXPECT_EQ(cv::countNonZero(masked.valid(hole)), 0);
  EXPECT_EQ(cv::countNonZero(masked.valid), size.area() - hole.area());
  LoadOptions half;
  half.max_side = 25;
  const Image masked_half = LoadImage(dir + "/masked.tif", half);
  ASSERT_EQ(masked_half.valid.size(), cv::Size(25, 20));
  EXPECT_EQ(masked_half.valid.at<uchar>(5, 10), 0);  // about file pixel (21, 11): the hole
  EXPECT_EQ(masked_half.valid.at<uchar>(15, 20), 255);

  // A float raster's NaN is nodata even without a nodata value.
  cv::Mat f(size, CV_32FC1, cv::Scalar(1.0f));
  f.at<float>(3, 4) = std::numeric_limits<float>::quiet_NaN();
  f.at<float>(3, 5) = std::numeric_limits<float>::infinity();
  WriteGeoTiff(dir + "/f.tif", {f}, GDT_Float32);
  const Image fl = LoadImage(dir + "/f.tif");
  EXPECT_EQ(cv::countNonZero(fl.valid), size.area() - 2);
  EXPECT_EQ(fl.valid.at<uchar>(3, 4), 0);
  EXPECT_EQ(fl.valid.at<uchar>(3, 5), 0);

  // Without any of these, no mask.
  WriteGeoTiff(dir + "/plain.tif", {Pattern8(size)}, GDT_Byte);
  EXPECT_TRUE(LoadImage(dir + "/plain.tif").valid.empty());
}

TEST(ImageLoad, PixelLimitCountsHugeHeadersIn64Bits) {
  // A sparse 65536 x 65536 GeoTIFF (4.3 Gpx; its int product overflows to 0): over the default limit.
  GDALAllRegister();
  const std::string path = test::TempDir("image-huge") + "/huge.tif";
  char** opts = CSLSetNameValue(nullptr, "SPARSE_OK", "TRUE");
  opts = CSLSetNameValue(opts, "TILED", "YES");
  GDALDatasetH ds = GDALCreate(GDALGetDriverByName("GTiff"), path.c_str(), 65536, 65536, 1, GDT_Byte, opts);
  CSLDestroy(opts);
  ASSERT_NE(ds, nullptr);
  GDALClose(ds);
  try {
    LoadImage(path);
    ADD_FAILURE() << "a 65536 x 65536 raster was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("too large"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("4.29"), std::string::npos) << e.what();
  }
}

TEST(ImageLoad, OptionsCheck) {
  LoadOptions options;
  EXPECT_NO_THROW(options.Check());
  options.max_pixels = 0;
  EXPECT_THROW(options.Check(), Error);
  options = {};
  options.max_side = -1;
  EXPECT_THROW(options.Check(), Error);
  options = {};
  options.window = cv::Rect(-1, 0, 5, 5);
  EXPECT_THROW(options.Check(), Error);
  options.window = cv::Rect(1, 1, 0, 5);
  EXPECT_THROW(options.Check(), Error);
}

TEST(ImageLoad, RealSrifJpeg) {
  MAPGLUE_REQUIRE_SHARED(path, "srif/Optical-Map/pair1_1.jpg");
  const Image img = LoadImage(path);
  EXPECT_EQ(img.size(), cv::Size(400, 400));
  EXPECT_EQ(img.rgb.type(), CV_8UC3);
  cv::Mat bgr = cv::imread(path, cv::IMREAD_COLOR);
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  EXPECT_EQ(cv::norm(img.rgb, rgb, cv::NORM_INF), 0);
  LoadOptions options;
  options.max_side = 200;
  EXPECT_EQ(LoadImage(path, options).size(), cv::Size(200, 200));
}

TEST(ImageResize, ResizeToMaxSide) {
  const Image img = ImageFromRgb(cv::Mat(100, 60, CV_8UC3, cv::Scalar(1, 2, 3)), "mem");
  EXPECT_EQ(img.source, "mem");
  EXPECT_EQ(img.original_size, cv::Size(60, 100));
  cv::Matx33d s;
  const Image same = ResizeToMaxSide(img, 100, &s);
  EXPECT_EQ(same.rgb.data, img.rgb.data);  // no copy
  ExpectMatxNear(s, cv::Matx33d::eye());
  EXPECT_EQ(ResizeToMaxSide(img, 0).rgb.data, img.rgb.data);

  const Image half = ResizeToMaxSide(img, 50, &s);
  EXPECT_EQ(half.size(), cv::Size(30, 50));
  EXPECT_EQ(half.original_size, cv::Size(60, 100));
  ExpectMatxNear(s, ResizeTransform(cv::Size(60, 100), cv::Size(30, 50)));
  ExpectMatxNear(half.from_original, s);
  EXPECT_EQ(half.rgb.at<cv::Vec3b>(10, 10), cv::Vec3b(1, 2, 3));
  // The validity mask follows (nearest neighbour).
  Image holed = img;
  holed.valid = cv::Mat(img.size(), CV_8UC1, cv::Scalar(255));
  holed.valid(cv::Rect(0, 0, 30, 50)).setTo(0);
  const Image holed_half = ResizeToMaxSide(holed, 50);
  ASSERT_EQ(holed_half.valid.size(), cv::Size(30, 50));
  EXPECT_EQ(cv::countNonZero(holed_half.valid), 30 * 50 - 15 * 25);
  // Composes with an earlier transform.
  const Image quarter = ResizeToMaxSide(half, 25);
  ExpectMatxNear(quarter.from_original, ResizeTransform(cv::Size(30, 50), cv::Size(15, 25)) * s);
  EXPECT_THROW(ResizeToMaxSide(img, -1), Error);
  EXPECT_THROW(ImageFromRgb(cv::Mat(4, 4, CV_8UC1)), Error);
}

TEST(ImageSave, SaveImageRoundTrip) {
  const std::string dir = test::TempDir("image-save");
  cv::Mat red(7, 9, CV_8UC3, cv::Scalar(255, 0, 0));  // RGB red
  SaveImage(dir + "/out/red.png", red);
  EXPECT_EQ(std::distance(fs::directory_iterator(dir + "/out"), fs::directory_iterator()), 1);
  EXPECT_EQ(LoadImage(dir + "/out/red.png").rgb.at<cv::Vec3b>(3, 3), cv::Vec3b(255, 0, 0));
  const cv::Mat gray = Pattern8({10, 10});
  SaveImage(dir + "/gray.png", gray);
  EXPECT_EQ(cv::norm(LoadImage(dir + "/gray.png").Gray(), gray, cv::NORM_INF), 0);
  try {
    SaveImage(dir + "/bad.unknownext", red);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.unknownext"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir + "/bad.unknownext"));
  EXPECT_THROW(SaveImage(dir + "/x.png", cv::Mat()), Error);
}

}  // namespace
}  // namespace mapglue
