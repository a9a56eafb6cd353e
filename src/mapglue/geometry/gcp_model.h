// Global models fitted to control points (GCPs): a homography, an affine map, or a polynomial of
// order 2 or 3 as GDAL's GCP transformer uses them (`gdalwarp -order N`), each with its inverse,
// fitted robustly (RANSAC over minimal samples, then least squares on the inliers, repeated).
#pragma once

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/geometry/homography.h"

namespace mapglue {

// The names `--transform` accepts: homography, affine, poly2, poly3.
const std::vector<std::string>& GcpTransformNames();

// A fitted src -> ref model (pixel coordinates of both images, 0-based, pixel centres).
struct GcpModel {
  std::string transform = "homography";  // a name of GcpTransformNames()
  // homography and affine: ref = H src (affine: the last row is 0 0 1).
  Homography H = Homography::eye();
  // Polynomials (affine included: order 1): ref.x = sum_k forward_x[k] t_k(u, v), where
  // (u, v) = (src - src_center) / scale and the terms t_k are 1, u, v, u^2, u v, v^2, u^3, u^2 v,
  // u v^2, v^3 (the first 3, 6 or 10); inverse_* map ref -> src likewise with ref_center.
  int order = 0;
  cv::Point2d src_center, ref_center;
  double src_scale = 1, ref_scale = 1;
  std::vector<double> forward_x, forward_y, inverse_x, inverse_y;

  cv::Point2d Forward(const cv::Point2d& src) const;  // src pixel -> ref pixel
  // ref pixel -> src pixel (polynomials: the inverse polynomial polished by Newton steps on Forward)
  cv::Point2d Inverse(const cv::Point2d& ref) const;
  // A homography that equals the model (homography, affine), or its affine part at src_center
  // for the polynomials (for drawings and coarse uses).
  Homography Approximation() const;
};

// The model as JSON: transform, H (homography/affine), the polynomial coefficients and their
// normalisation.
nlohmann::json GcpModelJson(const GcpModel& model);

struct GcpFitOptions {
  std::string transform = "homography";
  double threshold_px = 3;  // a point is an inlier when |Forward(src) - ref| <= this (ref pixels)
  int iterations = 2000;    // RANSAC samples
  int seed = 0;
  void Check() const;
};

struct GcpFitResult {
  bool success = false;
  std::string failure;                // why not, when !success
  GcpModel model;
  std::vector<double> residuals_px;   // [N] |Forward(src) - ref|, ref pixels
  std::vector<uint8_t> inliers;       // [N]
  int num_inliers = 0;
  double rms_px = 0;                  // over the inliers
};

// The fewest points that determine a transform (homography 4, affine 3, poly2 6, poly3 10).
int MinimalGcps(const std::string& transform);

// Fits options.transform to src[i] -> ref[i] robustly. Fewer points than MinimalGcps (or than
// minimal + 1 inliers) or a degenerate layout is a failed result, never an exception.
GcpFitResult FitGcpModel(const std::vector<cv::Point2d>& src, const std::vector<cv::Point2d>& ref,
                         const GcpFitOptions& options = {});

}  // namespace mapglue
