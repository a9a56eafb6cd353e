// Coarse annotation (paper III.B.1): manual control points -> one homography by RANSAC, refused
// unless the reprojection error of the inliers is within the tolerance.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/geometry/homography.h"

namespace mapglue {

// One manually picked correspondence, in 0-based pixels (centre of the top-left pixel = (0, 0)).
struct ControlPoint {
  cv::Point2d src;  // in the image to be registered (the future L tiles)
  cv::Point2d ref;  // in the target image (the future R tiles)
  int line = 0;     // line of the file it came from (1-based), to name it in messages
};

// Reads control points from
//  - a CSV `x_src,y_src,x_ref,y_ref[,...]` (0-based pixels; optional header line; `#` comments,
//    blank lines skipped; extra columns ignored; `,`, `;` or tabs as separators), or
//  - a QGIS Georeferencer `.points` file (recognised by its extension or its `mapX` header): the
//    columns are found by name: sourceX/sourceY (or pixelX/pixelY in old QGIS), mapX, mapY and
//    enable (rows with enable = 0 are skipped). QGIS source pixels have the origin at the image's
//    top-left corner with y negative downwards, so x_src = sourceX - 0.5, y_src = -sourceY - 0.5.
//    mapX/mapY are converted with `ref_geotransform` when given (GDAL order: the world position of
//    pixel corner (col, row) is gt[0] + col gt[1] + row gt[2], gt[3] + col gt[4] + row gt[5]; then
//    x_ref = col - 0.5, y_ref = row - 0.5); without one they are taken as QGIS pixel coordinates of
//    an ungeoreferenced reference, like the source: x_ref = mapX - 0.5, y_ref = -mapY - 0.5.
// `qgis`, when given, tells whether the file was a QGIS one (whose mapX/mapY mean nothing as pixels
// of a georeferenced reference without its geotransform: the caller may refuse it then).
// Throws Error naming the file and line on malformed input or when no point is found.
std::vector<ControlPoint> ReadControlPoints(const std::string& path, const std::vector<double>& ref_geotransform = {},
                                            bool* qgis = nullptr);

// The inverse of ReadControlPoints for a QGIS Georeferencer `.points` file: a first line
// `#CRS: <wkt>` when `wkt` is non-empty, the header mapX,mapY,sourceX,sourceY,enable,dX,dY,residual
// and one enabled row per point, with the same conventions (map coordinates from
// `ref_geotransform`, or QGIS pixel coordinates of the reference without one). `residuals`
// (empty, or one per point: the fitted position minus the reference position, reference pixels)
// fill dX, dY and residual; they are 0 otherwise.
std::string QgisPointsText(const std::vector<ControlPoint>& points, const std::vector<double>& ref_geotransform = {},
                           const std::string& wkt = "", const std::vector<cv::Point2d>& residuals = {});

// Warnings for points outside an image of the given size (an empty size is not checked).
std::vector<std::string> PointsOutside(const std::vector<ControlPoint>& points, const cv::Size& src_size,
                                       const cv::Size& ref_size);

struct CoarseOptions {
  // Accept only when the RMS reprojection error of the inliers is at most this (paper: 3 px).
  double max_rms_px = 3.0;
  // A point whose residual exceeds this is an outlier (a mistaken click); used by RANSAC and after
  // the least-squares refit. Outliers are reported but do not count in the RMS.
  double outlier_px = 8.0;
  // Refuse when fewer than this fraction of the points are inliers (too many bad clicks).
  double min_inlier_fraction = 0.8;
  // Warn (not refuse) below this many points: the paper uses about 200, uniformly spread.
  int warn_below_points = 100;
  int seed = 0;
  void Check() const;
};

struct ControlPointResidual {
  int index = 0;        // position in the input
  int line = 0;         // line in the file (0 when not read from a file)
  double residual = 0;  // |H src - ref| in reference pixels
  bool inlier = false;
};

struct CoarseResult {
  Homography H_ref_from_src = Homography::eye();
  std::vector<ControlPointResidual> residuals;  // one per input point, in input order
  int num_points = 0;
  int num_inliers = 0;
  double rms_px = 0;  // over the inliers
  double max_px = 0;  // largest inlier residual
  std::vector<std::string> warnings;
};

// Estimates H_ref_from_src (RANSAC with MAGSAC++, then a least-squares refit on the inliers) and
// checks it. Throws Error when there are fewer than 4 points, no homography is found, or the
// result is refused (RMS above max_rms_px or too many outliers); the message names the worst
// points (index, file line, residual).
CoarseResult EstimateCoarse(const std::vector<ControlPoint>& points, const CoarseOptions& options = {});

}  // namespace mapglue
