// The georeferenced outputs of `mapglue register`, written with GDAL (behind a GDAL-free header):
// SRC warped into REF's CRS, and SRC unresampled with the control points attached.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/geometry/gcp_model.h"
#include "mapglue/io/raster.h"

namespace mapglue {

struct GeorefTiffInfo {
  cv::Size size;                     // of the written raster
  std::vector<double> geotransform;  // its (north-up) geotransform
};

// Warps `src` (every band, its own data type; an alpha band of SRC is honoured) into `ref`'s CRS
// with GDAL's warper through `model` (SRC pixels -> REF pixels) and ref.geotransform: north up,
// the extent and resolution GDAL suggests for SRC's footprint (about SRC's own resolution),
// bilinear (nearest for a palette), an alpha band outside SRC, tiled and DEFLATE-compressed, with
// overviews when larger than 2048 px. Written atomically to `path`. Throws Error when `ref` is
// not georeferenced or GDAL fails (the message names the file).
GeorefTiffInfo WriteGeorefTiff(const std::string& src, const GcpModel& model, const Georeference& ref,
                               const std::string& path);

// Writes a VRT of `src`, unresampled, carrying the control points (SRC pixels -> REF pixels,
// converted to GDAL's pixel corners and REF's map coordinates) and REF's CRS, without SRC's own
// geotransform, so `gdalwarp -order 1 path out.tif` (or QGIS) redoes the warp. Atomically.
void WriteGcpVrt(const std::string& src, const std::vector<cv::Point2d>& src_points,
                 const std::vector<cv::Point2d>& ref_points, const Georeference& ref, const std::string& path);

}  // namespace mapglue
