#include "mapglue/geometry/gcp_model.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <opencv2/calib3d.hpp>
#include <random>

#include "mapglue/core/error.h"
#include "mapglue/core/json_util.h"

namespace mapglue {

const std::vector<std::string>& GcpTransformNames() {
  static const std::vector<std::string> names = {"homography", "affine", "poly2", "poly3"};
  return names;
}

int MinimalGcps(const std::string& transform) {
  if (transform == "homography") return 4;
  if (transform == "affine") return 3;
  if (transform == "poly2") return 6;
  if (transform == "poly3") return 10;
  Fail("unknown transform \"", transform, "\" (expected homography, affine, poly2 or poly3)");
}

void GcpFitOptions::Check() const {
  MinimalGcps(transform);
  Require(std::isfinite(threshold_px) && threshold_px > 0, "GCP fit: threshold_px must be > 0, got ", threshold_px);
  Require(iterations >= 1, "GCP fit: iterations must be >= 1, got ", iterations);
}

namespace {

int PolyOrder(const std::string& transform) {
  return transform == "affine" ? 1 : transform == "poly2" ? 2 : transform == "poly3" ? 3 : 0;
}

int TermCount(int order) { return (order + 1) * (order + 2) / 2; }

// The terms 1, u, v, u^2, u v, v^2, u^3, u^2 v, u v^2, v^3 (the first TermCount(order)).
void Terms(double u, double v, int order, double* t) {
  int k = 0;
  for (int degree = 0; degree <= order; ++degree)
    for (int j = 0; j <= degree; ++j) t[k++] = std::pow(u, degree - j) * std::pow(v, j);
}

double Evaluate(const std::vector<double>& c, double u, double v, int order) {
  double t[10];
  Terms(u, v, order, t);
  double s = 0;
  for (size_t k = 0; k < c.size(); ++k) s += c[k] * t[k];
  return s;
}

// Centre and scale (RMS distance from the centre / sqrt 2) of points.
void Normalisation(const std::vector<cv::Point2d>& p, cv::Point2d* center, double* scale) {
  cv::Point2d c(0, 0);
  for (const auto& q : p) c += q;
  c *= 1.0 / std::max<size_t>(1, p.size());
  double s = 0;
  for (const auto& q : p) s += (q - c).dot(q - c);
  s = std::sqrt(s / std::max<size_t>(1, p.size()) / 2);
  *center = c;
  *scale = s > 1e-9 ? s : 1.0;
}

// Least squares of `to` as polynomials of `from` (normalised by center/scale); false when the
// layout does not determine them (rank-deficient).
bool SolvePolynomial(const std::vector<cv::Point2d>& from, const std::vector<cv::Point2d>& to, int order,
                     const cv::Point2d& center, double scale, std::vector<double>* cx, std::vector<double>* cy) {
  const int k = TermCount(order), n = static_cast<int>(from.size());
  if (n < k) return false;
  cv::Mat a(n, k, CV_64F), b(n, 2, CV_64F);
  for (int i = 0; i < n; ++i) {
    Terms((from[i].x - center.x) / scale, (from[i].y - center.y) / scale, order, a.ptr<double>(i));
    b.at<double>(i, 0) = to[i].x;
    b.at<double>(i, 1) = to[i].y;
  }
  cv::Mat w;
  cv::SVD::compute(a, w);
  if (w.at<double>(k - 1) < 1e-9 * w.at<double>(0)) return false;
  cv::Mat x;
  if (!cv::solve(a, b, x, cv::DECOMP_SVD)) return false;
  cx->assign(k, 0);
  cy->assign(k, 0);
  for (int j = 0; j < k; ++j) {
    (*cx)[j] = x.at<double>(j, 0);
    (*cy)[j] = x.at<double>(j, 1);
  }
  return true;
}

// Least-squares fit of the transform to all given points (the inverse polynomial only when
// `with_inverse`); false when degenerate.
bool FitExactly(const std::string& transform, const std::vector<cv::Point2d>& src, const std::vector<cv::Point2d>& ref,
                GcpModel* model, bool with_inverse = true) {
  model->transform = transform;
  model->order = PolyOrder(transform);
  if (model->order == 0) {
    if (src.size() < 4) return false;
    cv::Mat h;
    try {
      h = cv::findHomography(src, ref, 0);
    } catch (const cv::Exception&) {
      return false;
    }
    if (h.empty()) return false;
    model->H = Normalize(Homography(h));
    return IsFinite(model->H);
  }
  Normalisation(src, &model->src_center, &model->src_scale);
  Normalisation(ref, &model->ref_center, &model->ref_scale);
  if (!SolvePolynomial(src, ref, model->order, model->src_center, model->src_scale, &model->forward_x,
                       &model->forward_y) ||
      (with_inverse && !SolvePolynomial(ref, src, model->order, model->ref_center, model->ref_scale, &model->inverse_x,
                       &model->inverse_y)))
    return false;
  if (model->order == 1) {
    const auto& fx = model->forward_x;
    const auto& fy = model->forward_y;
    const double s = model->src_scale, cx = model->src_center.x, cy = model->src_center.y;
    model->H = Homography(fx[1] / s, fx[2] / s, fx[0] - (fx[1] * cx + fx[2] * cy) / s,  //
                          fy[1] / s, fy[2] / s, fy[0] - (fy[1] * cx + fy[2] * cy) / s,  //
                          0, 0, 1);
    if (!IsFinite(model->H)) return false;
  }
  return true;
}

std::vector<double> Residuals(const GcpModel& m, const std::vector<cv::Point2d>& src,
                              const std::vector<cv::Point2d>& ref) {
  std::vector<double> e(src.size());
  for (size_t i = 0; i < src.size(); ++i) {
    const double d = cv::norm(m.Forward(src[i]) - ref[i]);
    e[i] = std::isfinite(d) ? d : std::numeric_limits<double>::infinity();
  }
  return e;
}

}  // namespace

cv::Point2d GcpModel::Forward(const cv::Point2d& src) const {
  if (order <= 1) return Project(H, src);
  const double u = (src.x - src_center.x) / src_scale, v = (src.y - src_center.y) / src_scale;
  return {Evaluate(forward_x, u, v, order), Evaluate(forward_y, u, v, order)};
}

cv::Point2d GcpModel::Inverse(const cv::Point2d& ref) const {
  if (order <= 1) return Project(Invert(H), ref);
  const double u = (ref.x - ref_center.x) / ref_scale, v = (ref.y - ref_center.y) / ref_scale;
  cv::Point2d p(Evaluate(inverse_x, u, v, order), Evaluate(inverse_y, u, v, order));
  // The inverse polynomial is an approximation (a polynomial's inverse is not one): a few Newton
  // steps on the forward model make Inverse(Forward(p)) = p.
  const double d = src_scale * 1e-4;
  for (int it = 0; it < 4; ++it) {
    const cv::Point2d e = ref - Forward(p);
    if (!std::isfinite(e.x) || !std::isfinite(e.y) || std::hypot(e.x, e.y) < 1e-9) break;
    const cv::Point2d jx = (Forward(p + cv::Point2d(d, 0)) - Forward(p - cv::Point2d(d, 0))) * (0.5 / d);
    const cv::Point2d jy = (Forward(p + cv::Point2d(0, d)) - Forward(p - cv::Point2d(0, d))) * (0.5 / d);
    const double det = jx.x * jy.y - jy.x * jx.y;
    if (std::abs(det) < 1e-12) break;
    p += cv::Point2d((jy.y * e.x - jy.x * e.y) / det, (-jx.y * e.x + jx.x * e.y) / det);
  }
  return p;
}

Homography GcpModel::Approximation() const {
  if (order <= 1) return H;
  // The Jacobian at src_center by central differences, and the translation there.
  const double d = src_scale * 1e-3;
  const cv::Point2d c = src_center, f = Forward(c);
  const cv::Point2d dx = (Forward(c + cv::Point2d(d, 0)) - Forward(c - cv::Point2d(d, 0))) * (0.5 / d);
  const cv::Point2d dy = (Forward(c + cv::Point2d(0, d)) - Forward(c - cv::Point2d(0, d))) * (0.5 / d);
  return Homography(dx.x, dy.x, f.x - dx.x * c.x - dy.x * c.y,  //
                    dx.y, dy.y, f.y - dx.y * c.x - dy.y * c.y,  //
                    0, 0, 1);
}

nlohmann::json GcpModelJson(const GcpModel& m) {
  nlohmann::json j = {{"transform", m.transform}};
  if (m.order <= 1) j["H_ref_from_src"] = HomographyJson(m.H);
  if (m.order >= 1) {
    j["polynomial"] = {
        {"order", m.order},
        {"terms", "1, u, v, u^2, u v, v^2, u^3, u^2 v, u v^2, v^3 (the first 3, 6 or 10); (u, v) = (p - center) / scale"},
        {"src_center", {m.src_center.x, m.src_center.y}},
        {"src_scale", m.src_scale},
        {"ref_center", {m.ref_center.x, m.ref_center.y}},
        {"ref_scale", m.ref_scale},
        {"forward_x", m.forward_x},
        {"forward_y", m.forward_y},
        {"inverse_x", m.inverse_x},
        {"inverse_y", m.inverse_y}};
  }
  return j;
}

GcpFitResult FitGcpModel(const std::vector<cv::Point2d>& src, const std::vector<cv::Point2d>& ref,
                         const GcpFitOptions& options) {
  options.Check();
  Require(src.size() == ref.size(), "GCP fit: ", src.size(), " source points but ", ref.size(), " reference points");
  GcpFitResult r;
  r.model.transform = options.transform;
  const int n = static_cast<int>(src.size()), k = MinimalGcps(options.transform);
  if (n < k + 1) {
    r.failure = detail::Concat("a ", options.transform, " needs at least ", k + 1, " control points, got ", n);
    return r;
  }
  auto count = [&](const std::vector<double>& e) {
    return static_cast<int>(std::count_if(e.begin(), e.end(), [&](double v) { return v <= options.threshold_px; }));
  };
  // RANSAC over minimal samples (all points at once when there are few).
  std::mt19937 rng(static_cast<uint32_t>(options.seed));
  std::vector<int> index(n);
  std::iota(index.begin(), index.end(), 0);
  GcpModel best;
  int best_count = -1;
  const int iterations = n <= k + 2 ? 1 : options.iterations;
  for (int it = 0; it < iterations; ++it) {
    std::vector<cv::Point2d> s, d;
    if (iterations == 1) {
      s = src;
      d = ref;
    } else {
      for (int j = 0; j < k; ++j) std::swap(index[j], index[j + rng() % (n - j)]);
      for (int j = 0; j < k; ++j) {
        s.push_back(src[index[j]]);
        d.push_back(ref[index[j]]);
      }
    }
    GcpModel m;
    if (!FitExactly(options.transform, s, d, &m, false)) continue;
    const int c = count(Residuals(m, src, ref));
    if (c > best_count) {
      best_count = c;
      best = m;
    }
  }
  if (best_count < k + 1) {
    r.failure = detail::Concat("no ", options.transform, " fits at least ", k + 1, " of the ", n,
                               " control points within ", options.threshold_px, " px");
    return r;
  }
  // Least squares on the inliers, inliers recomputed, until they settle.
  std::vector<double> e = Residuals(best, src, ref);
  for (int round = 0; round < 10; ++round) {
    std::vector<cv::Point2d> s, d;
    for (int i = 0; i < n; ++i)
      if (e[i] <= options.threshold_px) {
        s.push_back(src[i]);
        d.push_back(ref[i]);
      }
    GcpModel m;
    if (static_cast<int>(s.size()) < k + 1 || !FitExactly(options.transform, s, d, &m)) break;
    std::vector<double> e2 = Residuals(m, src, ref);
    const bool same = count(e2) == static_cast<int>(s.size());
    best = m;
    e = std::move(e2);
    if (same) break;
  }
  r.model = best;
  r.residuals_px = e;
  r.inliers.assign(n, 0);
  double sum = 0;
  for (int i = 0; i < n; ++i)
    if (e[i] <= options.threshold_px) {
      r.inliers[i] = 1;
      ++r.num_inliers;
      sum += e[i] * e[i];
    }
  if (r.num_inliers < k + 1) {
    r.failure = detail::Concat("only ", r.num_inliers, " of ", n, " control points fit the ", options.transform);
    return r;
  }
  r.rms_px = std::sqrt(sum / r.num_inliers);
  r.success = true;
  return r;
}

}  // namespace mapglue
