#include "mapglue/annotate/coarse.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <sstream>
#include <opencv2/calib3d.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/text.h"
#include "mapglue/geometry/estimator.h"
#include "mapglue/io/raster.h"

namespace mapglue {
namespace {

std::vector<std::string> SplitFields(const std::string& line) {
  std::vector<std::string> out;
  std::string field;
  for (char c : line) {
    if (c == ',' || c == ';' || c == '\t') {
      out.push_back(Trim(field));
      field.clear();
    } else {
      field += c;
    }
  }
  out.push_back(Trim(field));
  return out;
}

bool ParseNumber(const std::string& text, double* value) { return ParseDouble(text, value) && std::isfinite(*value); }

int FindColumn(const std::vector<std::string>& header, std::initializer_list<const char*> names) {
  for (size_t i = 0; i < header.size(); ++i)
    for (const char* n : names)
      if (ToLower(header[i]) == ToLower(n)) return static_cast<int>(i);
  return -1;
}

}  // namespace

std::vector<std::string> PointsOutside(const std::vector<ControlPoint>& points, const cv::Size& src_size,
                                       const cv::Size& ref_size) {
  std::vector<std::string> warnings;
  auto outside = [](const cv::Point2d& p, const cv::Size& s) {
    return !s.empty() && (p.x < -0.5 || p.y < -0.5 || p.x > s.width - 0.5 || p.y > s.height - 0.5);
  };
  for (size_t i = 0; i < points.size(); ++i) {
    const bool s = outside(points[i].src, src_size), r = outside(points[i].ref, ref_size);
    if (s || r)
      warnings.push_back(detail::Concat("control point #", i + 1, " (line ", points[i].line, ") lies outside the ",
                                        s ? "source" : "reference", " image"));
  }
  return warnings;
}

std::vector<ControlPoint> ReadControlPoints(const std::string& path, const std::vector<double>& ref_geotransform,
                                            bool* qgis_file) {
  std::ifstream in(path);
  Require(in.good(), path, ": cannot open the control-point file");
  Require(ref_geotransform.empty() || ref_geotransform.size() == 6, "a geotransform has 6 numbers, got ",
          ref_geotransform.size());
  std::vector<double> inverse(6, 0.0);
  if (!ref_geotransform.empty())
    Require(InvertGeotransform(ref_geotransform, &inverse), path, ": the reference geotransform is not invertible");
  const bool qgis_ext = ToLower(std::filesystem::path(path).extension().string()) == ".points";
  bool qgis = false, seen_data = false;
  int col_mx = -1, col_my = -1, col_sx = -1, col_sy = -1, col_enable = -1;
  std::vector<ControlPoint> points;
  std::string raw;
  int line_no = 0;
  while (std::getline(in, raw)) {
    ++line_no;
    const std::string line = Trim(raw);
    if (line.empty() || line[0] == '#') continue;  // QGIS writes "#CRS: ..." first
    const auto f = SplitFields(line);
    double v0 = 0;
    if (!seen_data && !ParseNumber(f[0], &v0)) {  // a header line
      col_mx = FindColumn(f, {"mapX"});
      col_my = FindColumn(f, {"mapY"});
      col_sx = FindColumn(f, {"sourceX", "pixelX"});
      col_sy = FindColumn(f, {"sourceY", "pixelY"});
      col_enable = FindColumn(f, {"enable"});
      qgis = col_mx >= 0;
      if (qgis)
        Require(col_my >= 0 && col_sx >= 0 && col_sy >= 0, path, ":", line_no,
                ": a QGIS .points header needs mapX, mapY, sourceX (or pixelX) and sourceY (or pixelY)");
      seen_data = true;
      continue;
    }
    seen_data = true;
    Require(!qgis_ext || qgis, path, ": a QGIS .points file must start with a mapX,mapY,sourceX,sourceY header");
    auto number = [&](int col, const char* what) {
      Require(col < static_cast<int>(f.size()), path, ":", line_no, ": missing column ", what);
      double v = 0;
      Require(ParseNumber(f[col], &v), path, ":", line_no, ": '", f[col], "' is not a number (", what, ")");
      return v;
    };
    ControlPoint p;
    p.line = line_no;
    if (qgis) {
      if (col_enable >= 0 && col_enable < static_cast<int>(f.size()) && number(col_enable, "enable") == 0) continue;
      const double sx = number(col_sx, "sourceX"), sy = number(col_sy, "sourceY");
      const double mx = number(col_mx, "mapX"), my = number(col_my, "mapY");
      p.src = {sx - 0.5, -sy - 0.5};
      if (!ref_geotransform.empty()) {
        const double col = inverse[0] + mx * inverse[1] + my * inverse[2];
        const double row = inverse[3] + mx * inverse[4] + my * inverse[5];
        p.ref = {col - 0.5, row - 0.5};
      } else {
        p.ref = {mx - 0.5, -my - 0.5};
      }
    } else {
      Require(f.size() >= 4, path, ":", line_no, ": expected x_src,y_src,x_ref,y_ref, got ", f.size(), " fields");
      p.src = {number(0, "x_src"), number(1, "y_src")};
      p.ref = {number(2, "x_ref"), number(3, "y_ref")};
    }
    points.push_back(p);
  }
  Require(!points.empty(), path, ": no control points found");
  if (qgis_file) *qgis_file = qgis;
  return points;
}

std::string QgisPointsText(const std::vector<ControlPoint>& points, const std::vector<double>& ref_geotransform,
                           const std::string& wkt, const std::vector<cv::Point2d>& residuals) {
  Require(ref_geotransform.empty() || ref_geotransform.size() == 6, "a geotransform has 6 numbers, got ",
          ref_geotransform.size());
  Require(residuals.empty() || residuals.size() == points.size(), "QgisPointsText: ", residuals.size(),
          " residuals for ", points.size(), " points");
  std::ostringstream out;
  out.precision(15);
  if (!wkt.empty()) out << "#CRS: " << wkt << "\n";
  out << "mapX,mapY,sourceX,sourceY,enable,dX,dY,residual\n";
  for (size_t i = 0; i < points.size(); ++i) {
    const double col = points[i].ref.x + 0.5, row = points[i].ref.y + 0.5;
    double mx = col, my = -row;
    if (!ref_geotransform.empty()) {
      const auto& g = ref_geotransform;
      mx = g[0] + col * g[1] + row * g[2];
      my = g[3] + col * g[4] + row * g[5];
    }
    const cv::Point2d d = residuals.empty() ? cv::Point2d() : residuals[i];
    out << mx << "," << my << "," << points[i].src.x + 0.5 << "," << -(points[i].src.y + 0.5) << ",1," << d.x << ","
        << d.y << "," << std::hypot(d.x, d.y) << "\n";
  }
  return out.str();
}

void CoarseOptions::Check() const {
  Require(max_rms_px > 0, "coarse: max RMS must be > 0 px, got ", max_rms_px);
  Require(outlier_px >= max_rms_px, "coarse: the outlier threshold (", outlier_px,
          " px) must be at least the max RMS (", max_rms_px, " px)");
  Require(min_inlier_fraction > 0 && min_inlier_fraction <= 1, "coarse: min inlier fraction must be in (0, 1], got ",
          min_inlier_fraction);
  Require(warn_below_points >= 0, "coarse: warn_below_points must be >= 0");
}

CoarseResult EstimateCoarse(const std::vector<ControlPoint>& points, const CoarseOptions& options) {
  options.Check();
  const int n = static_cast<int>(points.size());
  Require(n >= 4, "coarse: a homography needs at least 4 control points, got ", n);
  std::vector<cv::Point2f> src, ref;
  for (const auto& p : points) {
    src.emplace_back(static_cast<float>(p.src.x), static_cast<float>(p.src.y));
    ref.emplace_back(static_cast<float>(p.ref.x), static_cast<float>(p.ref.y));
  }
  RansacOptions ransac;
  ransac.threshold = options.outlier_px;
  ransac.seed = options.seed;
  const HomographyResult robust = EstimateHomography(src, ref, ransac);
  Require(robust.success, "coarse: no homography fits the ", n, " control points (", robust.failure, ")");

  CoarseResult r;
  r.num_points = n;
  Homography H = robust.H;
  std::vector<bool> inlier = robust.inliers;
  auto residuals = [&](const Homography& h) {
    std::vector<double> e(n);
    for (int i = 0; i < n; ++i) e[i] = cv::norm(Project(h, points[i].src) - points[i].ref);
    return e;
  };
  // Least-squares refit on the inliers, twice (the inlier set may change once).
  for (int pass = 0; pass < 2; ++pass) {
    std::vector<cv::Point2d> s, d;
    for (int i = 0; i < n; ++i)
      if (inlier[i]) {
        s.push_back(points[i].src);
        d.push_back(points[i].ref);
      }
    if (s.size() < 4) break;
    cv::Mat h = cv::findHomography(s, d, 0);
    if (h.empty()) break;
    const Homography refit = Normalize(Homography(h.ptr<double>()));
    if (!IsFinite(refit)) break;
    H = refit;
    const auto e = residuals(H);
    for (int i = 0; i < n; ++i) inlier[i] = e[i] <= options.outlier_px;
  }
  r.H_ref_from_src = H;
  const auto e = residuals(H);
  double sum2 = 0;
  for (int i = 0; i < n; ++i) {
    r.residuals.push_back({i, points[i].line, e[i], inlier[i]});
    if (!inlier[i]) continue;
    ++r.num_inliers;
    sum2 += e[i] * e[i];
    r.max_px = std::max(r.max_px, e[i]);
  }
  r.rms_px = r.num_inliers > 0 ? std::sqrt(sum2 / r.num_inliers) : std::numeric_limits<double>::infinity();
  if (n < options.warn_below_points)
    r.warnings.push_back(detail::Concat("only ", n, " control points (the paper uses about 200, spread uniformly);",
                                        " the homography may be poorly constrained away from them"));
  if (r.num_inliers < n)
    r.warnings.push_back(detail::Concat(n - r.num_inliers, " of ", n, " control points are outliers (residual > ",
                                        options.outlier_px, " px) and were ignored"));

  const double fraction = static_cast<double>(r.num_inliers) / n;
  if (r.rms_px > options.max_rms_px || fraction < options.min_inlier_fraction) {
    std::vector<int> order(n);
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return e[a] > e[b]; });
    std::string worst;
    for (int j = 0; j < std::min(n, 8); ++j) {
      const int i = order[j];
      worst += detail::Concat(j ? ", " : "", "#", i + 1,
                              points[i].line ? detail::Concat(" (line ", points[i].line, ")") : std::string(), " ",
                              cv::format("%.2f", e[i]), " px");
    }
    Fail("coarse: homography refused: RMS reprojection error of the ", r.num_inliers, " inliers is ",
         cv::format("%.2f", r.rms_px), " px (limit ", options.max_rms_px, " px), inliers ", r.num_inliers, "/", n,
         " (minimum fraction ", options.min_inlier_fraction, "); worst points: ", worst,
         ". Correct or remove them and run again");
  }
  return r;
}

}  // namespace mapglue
