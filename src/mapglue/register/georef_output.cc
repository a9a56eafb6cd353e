#include "mapglue/register/georef_output.h"

#include <cpl_error.h>
#include <cpl_string.h>
#include <gdal.h>
#include <gdal_alg.h>
#include <gdal_utils.h>
#include <gdalwarper.h>

#include <cmath>
#include <filesystem>
#include <memory>
#include <sstream>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"

namespace mapglue {
namespace {

std::string GdalMessage() {
  const char* m = CPLGetLastErrorMsg();
  return m && *m ? std::string(" (GDAL: ") + m + ")" : std::string();
}

// Opens a raster read-only; throws Error naming it.
GDALDatasetH OpenRaster(const std::string& path) {
  GDALAllRegister();
  CPLErrorReset();
  GDALDatasetH ds = GDALOpen(path.c_str(), GA_ReadOnly);
  Require(ds != nullptr, path, ": cannot be opened by GDAL", GdalMessage());
  return ds;
}

// SRC pixel corners <-> REF map coordinates (dst_inverse empty) or pixel corners of an output
// raster with geotransform dst (dst_inverse its inverse), through the model.
struct ModelTransform {
  const GcpModel* model = nullptr;
  Georeference ref;
  std::vector<double> dst, dst_inverse;
};

int TransformPoints(void* arg, int dst_to_src, int count, double* x, double* y, double* /*z*/, int* success) {
  const auto* t = static_cast<const ModelTransform*>(arg);
  for (int i = 0; i < count; ++i) {
    cv::Point2d p;
    try {
      if (dst_to_src) {
        cv::Point2d map(x[i], y[i]);
        if (!t->dst.empty()) {
          const auto& g = t->dst;
          map = {g[0] + x[i] * g[1] + y[i] * g[2], g[3] + x[i] * g[4] + y[i] * g[5]};
        }
        p = t->model->Inverse(t->ref.ToPixel(map)) + cv::Point2d(0.5, 0.5);
      } else {
        p = t->ref.ToMap(t->model->Forward(cv::Point2d(x[i] - 0.5, y[i] - 0.5)));
        if (!t->dst_inverse.empty()) {
          const auto& g = t->dst_inverse;
          p = {g[0] + p.x * g[1] + p.y * g[2], g[3] + p.x * g[4] + p.y * g[5]};
        }
      }
    } catch (const Error&) {
      p = {NAN, NAN};
    }
    success[i] = std::isfinite(p.x) && std::isfinite(p.y);
    x[i] = success[i] ? p.x : HUGE_VAL;
    y[i] = success[i] ? p.y : HUGE_VAL;
  }
  return TRUE;
}

struct DatasetCloser {
  GDALDatasetH ds;
  ~DatasetCloser() {
    if (ds) GDALClose(ds);
  }
};

}  // namespace

GeorefTiffInfo WriteGeorefTiff(const std::string& src, const GcpModel& model, const Georeference& ref,
                               const std::string& path) {
  Require(ref.valid(), path, ": the reference has no georeferencing, so there is no map frame to warp into");
  GDALDatasetH in = OpenRaster(src);
  DatasetCloser close_in{in};
  const int bands = GDALGetRasterCount(in);
  Require(bands >= 1, src, ": has no bands");
  const bool src_alpha = bands > 1 && GDALGetRasterColorInterpretation(GDALGetRasterBand(in, bands)) == GCI_AlphaBand;
  const int warped_bands = src_alpha ? bands - 1 : bands;
  GDALRasterBandH first = GDALGetRasterBand(in, 1);
  const GDALDataType type = GDALGetRasterDataType(first);
  GDALColorTableH palette = GDALGetRasterColorTable(first);

  ModelTransform to_map{&model, ref, {}, {}};
  GeorefTiffInfo info;
  info.geotransform.assign(6, 0.0);
  double extent[4];
  CPLErrorReset();
  Require(GDALSuggestedWarpOutput2(in, TransformPoints, &to_map, info.geotransform.data(), &info.size.width,
                                   &info.size.height, extent, 0) == CE_None,
          path, ": GDAL cannot find the output extent of ", src, " under the model", GdalMessage());
  Require(info.size.width > 0 && info.size.height > 0 &&
              static_cast<double>(info.size.width) * info.size.height < 4.0e9,
          path, ": the warped extent is unusable (", info.size.width, " x ", info.size.height,
          " px): the model folds or explodes over SRC");
  ModelTransform to_dst{&model, ref, info.geotransform, {}};
  to_dst.dst_inverse.assign(6, 0.0);
  Require(GDALInvGeoTransform(info.geotransform.data(), to_dst.dst_inverse.data()) != 0, path,
          ": the suggested output geotransform is not invertible");

  WriteAtomically(path, [&](const std::string& tmp) {
    GDALDriverH gtiff = GDALGetDriverByName("GTiff");
    Require(gtiff != nullptr, "GDAL has no GTiff driver");
    char** create = nullptr;
    create = CSLSetNameValue(create, "TILED", "YES");
    create = CSLSetNameValue(create, "COMPRESS", "DEFLATE");
    create = CSLSetNameValue(create, "BIGTIFF", "IF_SAFER");
    if (warped_bands == 3 && !palette) create = CSLSetNameValue(create, "PHOTOMETRIC", "RGB");
    const int out_bands = warped_bands + 1;  // + alpha
    CPLErrorReset();
    GDALDatasetH out = GDALCreate(gtiff, tmp.c_str(), info.size.width, info.size.height, out_bands, type, create);
    CSLDestroy(create);
    Require(out != nullptr, path, ": GDAL cannot create the file", GdalMessage());
    DatasetCloser close_out{out};
    GDALSetGeoTransform(out, info.geotransform.data());
    if (!ref.wkt.empty()) GDALSetProjection(out, ref.wkt.c_str());
    GDALSetRasterColorInterpretation(GDALGetRasterBand(out, out_bands), GCI_AlphaBand);
    if (palette) GDALSetRasterColorTable(GDALGetRasterBand(out, 1), palette);

    GDALWarpOptions* w = GDALCreateWarpOptions();
    w->hSrcDS = in;
    w->hDstDS = out;
    w->nBandCount = warped_bands;
    w->panSrcBands = static_cast<int*>(CPLMalloc(sizeof(int) * warped_bands));
    w->panDstBands = static_cast<int*>(CPLMalloc(sizeof(int) * warped_bands));
    for (int b = 0; b < warped_bands; ++b) w->panSrcBands[b] = w->panDstBands[b] = b + 1;
    w->nSrcAlphaBand = src_alpha ? bands : 0;
    w->nDstAlphaBand = out_bands;
    w->eResampleAlg = palette ? GRA_NearestNeighbour : GRA_Bilinear;
    w->dfWarpMemoryLimit = 128.0 * 1024 * 1024;
    w->pfnTransformer = TransformPoints;
    w->pTransformerArg = &to_dst;
    w->papszWarpOptions = CSLSetNameValue(w->papszWarpOptions, "INIT_DEST", "0");
    GDALWarpOperationH op = GDALCreateWarpOperation(w);
    CPLErr err = op ? GDALChunkAndWarpImage(op, 0, 0, info.size.width, info.size.height) : CE_Failure;
    if (op) GDALDestroyWarpOperation(op);
    w->pTransformerArg = nullptr;
    GDALDestroyWarpOptions(w);
    Require(err == CE_None, path, ": GDAL's warper failed", GdalMessage());
    if (std::max(info.size.width, info.size.height) > 2048) {
      int levels[8], n = 0;
      for (int f = 2; n < 8 && std::max(info.size.width, info.size.height) / f >= 256; f *= 2) levels[n++] = f;
      err = GDALBuildOverviews(out, "AVERAGE", n, levels, 0, nullptr, nullptr, nullptr);
      Require(err == CE_None, path, ": GDAL cannot build overviews", GdalMessage());
    }
  });
  return info;
}

void WriteGcpVrt(const std::string& src, const std::vector<cv::Point2d>& src_points,
                 const std::vector<cv::Point2d>& ref_points, const Georeference& ref, const std::string& path) {
  Require(ref.valid(), path, ": the reference has no georeferencing, so the control points have no map coordinates");
  Require(src_points.size() == ref_points.size() && !src_points.empty(), path, ": no control points to write");
  GDALDatasetH in = OpenRaster(std::filesystem::absolute(src).string());
  DatasetCloser close_in{in};
  std::vector<std::string> args = {"-of", "VRT"};
  if (!ref.wkt.empty()) args.insert(args.end(), {"-a_srs", ref.wkt});
  for (size_t i = 0; i < src_points.size(); ++i) {
    const cv::Point2d map = ref.ToMap(ref_points[i]);
    auto text = [](double v) {
      std::ostringstream s;
      s.precision(15);
      s << v;
      return s.str();
    };
    args.insert(args.end(), {"-gcp", text(src_points[i].x + 0.5), text(src_points[i].y + 0.5), text(map.x), text(map.y)});
  }
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  GDALTranslateOptions* options = GDALTranslateOptionsNew(argv.data(), nullptr);
  Require(options != nullptr, path, ": GDAL refuses the translate options", GdalMessage());
  const std::unique_ptr<GDALTranslateOptions, decltype(&GDALTranslateOptionsFree)> free_options(options, GDALTranslateOptionsFree);
  WriteAtomically(path, [&](const std::string& tmp) {
    CPLErrorReset();
    int usage_error = 0;
    GDALDatasetH out = GDALTranslate(tmp.c_str(), in, options, &usage_error);
    if (out) GDALClose(out);
    Require(out != nullptr && !usage_error, path, ": GDAL cannot write the VRT", GdalMessage());
  });
}

}  // namespace mapglue
