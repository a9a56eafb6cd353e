#include "mapglue/align/refine_homography.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <mutex>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "mapglue/align/field_sampling.h"
#include "mapglue/align/structure.h"
#include "mapglue/core/error.h"

namespace mapglue {

using namespace field;  // ProjectFront, Inside, Sample, TurnAt

void RefineHomographyOptions::Check() const {
  Require(levels >= 1 && levels <= 8, "refine homography: levels must be in [1, 8], got ", levels);
  Require(min_level_side >= 16, "refine homography: min level side must be >= 16 px, got ", min_level_side);
  Require(max_iterations >= 1, "refine homography: max iterations must be >= 1, got ", max_iterations);
  Require(converge_px > 0, "refine homography: convergence threshold must be > 0 px, got ", converge_px);
  Require(feature_sigma > 0, "refine homography: feature sigma must be > 0, got ", feature_sigma);
  Require(feature_blur >= 0, "refine homography: feature blur must be >= 0, got ", feature_blur);
  Require(min_structure >= 0 && min_structure < 1, "refine homography: min structure must be in [0, 1), got ",
          min_structure);
  Require(max_samples >= 16, "refine homography: max samples must be >= 16, got ", max_samples);
  Require(min_samples >= 16, "refine homography: min samples must be >= 16, got ", min_samples);
  Require(min_samples <= max_samples, "refine homography: min samples (", min_samples,
          ") must not exceed max samples (", max_samples, ")");
  Require(loss_scale > 0, "refine homography: loss scale must be > 0, got ", loss_scale);
  Require(min_gain > -1 && min_gain < 1, "refine homography: min gain must be in (-1, 1), got ", min_gain);
  Require(min_score > -1 && min_score < 1, "refine homography: min score must be in (-1, 1), got ", min_score);
  Require(max_update_px > 0, "refine homography: max update must be > 0 px, got ", max_update_px);
  Require(min_overlap > 0 && min_overlap <= 1, "refine homography: min overlap must be in (0, 1], got ", min_overlap);
}

namespace {

// Fraction of a grid over `from` that `h` maps inside `to`.
double CoveredFraction(const Homography& h, const cv::Size& from, const cv::Size& to) {
  const int step = std::max(1, std::min(from.width, from.height) / 64);
  int total = 0, inside = 0;
  for (int y = 0; y < from.height; y += step)
    for (int x = 0; x < from.width; x += step) {
      ++total;
      double u, v;
      if (ProjectFront(h, x, y, &u, &v) && Inside(u, v, to, 0)) ++inside;
    }
  return total ? static_cast<double>(inside) / total : 0.0;
}

// Overlap of the two images under h: the larger of the fractions of image0 mapped into image1 and
// of image1 mapped back into image0 (one image may lie inside the other).
double OverlapFraction(const Homography& h, const cv::Size& size0, const cv::Size& size1) {
  const Homography hinv = Normalize(h.inv(cv::DECOMP_LU));
  return std::max(CoveredFraction(Normalize(h), size0, size1), CoveredFraction(hinv, size1, size0));
}

double Rho(RobustLoss loss, double k, double e) {
  if (loss == RobustLoss::kHuber) return e <= k ? 0.5 * e * e : k * (e - 0.5 * k);
  if (e >= k) return k * k / 6.0;
  const double t = 1.0 - (e / k) * (e / k);
  return k * k / 6.0 * (1.0 - t * t * t);
}

double Weight(RobustLoss loss, double k, double e) {
  if (loss == RobustLoss::kHuber) return e <= k ? 1.0 : k / e;
  if (e >= k) return 0.0;
  const double t = 1.0 - (e / k) * (e / k);
  return t * t;
}

// One pyramid level: the features of both images and the samples of image0.
struct Level {
  double scale = 1;
  cv::Size size0, size1;
  Homography S0, S1;  // level pixels from input pixels
  cv::Mat F0, F1;
  double cx = 0, cy = 0, norm = 1;  // normalised coordinates: x = norm * x~ + c
  // Samples (structured pixels of image0): position, normalised position, F0 and its gradient.
  std::vector<cv::Point2f> pos;
  std::vector<cv::Vec2f> pos_n, f0, g0x, g0y;
};

cv::Mat Resized(const cv::Mat& image, const cv::Size& size) {
  if (image.size() == size) return image;
  cv::Mat out;
  cv::resize(image, out, size, 0, 0, cv::INTER_AREA);
  return out;
}

Level MakeLevel(const cv::Mat& image0, const cv::Mat& image1, double scale, const RefineHomographyOptions& o) {
  Level l;
  l.scale = scale;
  auto scaled = [scale](const cv::Size& s) {
    return cv::Size(std::max(1, static_cast<int>(std::lround(s.width * scale))),
                    std::max(1, static_cast<int>(std::lround(s.height * scale))));
  };
  l.size0 = scaled(image0.size());
  l.size1 = scaled(image1.size());
  l.S0 = ResizeTransform(image0.size(), l.size0);
  l.S1 = ResizeTransform(image1.size(), l.size1);
  l.F0 = StructureFeatures(Resized(image0, l.size0), o.feature_sigma, o.feature_blur);
  l.F1 = StructureFeatures(Resized(image1, l.size1), o.feature_sigma, o.feature_blur);
  l.cx = (l.size0.width - 1) / 2.0;
  l.cy = (l.size0.height - 1) / 2.0;
  l.norm = std::max(l.size0.width, l.size0.height) / 2.0;

  // Structured pixels away from image0's border, thinned evenly (raster order) to max_samples.
  const int guard = StructureGuard(o.feature_sigma, o.feature_blur);
  const float t2 = static_cast<float>(o.min_structure * o.min_structure);
  auto structured = [&](int x, int y) {
    const cv::Vec2f f = l.F0.at<cv::Vec2f>(y, x);
    return f[0] * f[0] + f[1] * f[1] > t2;
  };
  size_t total = 0;
  for (int y = guard; y < l.size0.height - guard; ++y)
    for (int x = guard; x < l.size0.width - guard; ++x) total += structured(x, y);
  const size_t n = std::min(total, static_cast<size_t>(o.max_samples));
  l.pos.reserve(n);
  size_t index = 0, next = 0;  // keep candidate number floor(i * total / n) for i = 0, 1, ...
  for (int y = guard; y < l.size0.height - guard && l.pos.size() < n; ++y) {
    for (int x = guard; x < l.size0.width - guard && l.pos.size() < n; ++x) {
      if (!structured(x, y)) continue;
      if (index++ != next) continue;
      next = (l.pos.size() + 1) * total / n;
      l.pos.emplace_back(static_cast<float>(x), static_cast<float>(y));
      l.pos_n.emplace_back(static_cast<float>((x - l.cx) / l.norm), static_cast<float>((y - l.cy) / l.norm));
      l.f0.push_back(l.F0.at<cv::Vec2f>(y, x));
      l.g0x.push_back((l.F0.at<cv::Vec2f>(y, x + 1) - l.F0.at<cv::Vec2f>(y, x - 1)) * 0.5f);
      l.g0y.push_back((l.F0.at<cv::Vec2f>(y + 1, x) - l.F0.at<cv::Vec2f>(y - 1, x)) * 0.5f);
    }
  }
  return l;
}

using Mat8 = cv::Matx<double, 8, 8>;
using Vec8 = cv::Vec<double, 8>;

struct Evaluation {
  double cost = 0;  // mean robust cost over all samples (those outside image1 at the worst value)
  int valid = 0;
  Mat8 A;  // normal matrix and gradient (with the Jacobian only)
  Vec8 b;
};

// Residuals of all samples at h (level pixels); with `jacobian`, the IRLS normal equations too.
Evaluation Evaluate(const Level& l, const Homography& h, const RefineHomographyOptions& o, bool jacobian) {
  const int n = static_cast<int>(l.pos.size());
  const double guard = StructureGuard(o.feature_sigma, o.feature_blur);
  Evaluation e;
  e.A = Mat8::zeros();
  e.b = Vec8::all(0);
  const double k = o.loss_scale;
  const double worst = Rho(o.loss, k, 2.0);
  double cost = 0;
  for (int i = 0; i < n; ++i) {
    const double x = l.pos[i].x, y = l.pos[i].y;
    double u, v;
    if (!ProjectFront(h, x, y, &u, &v) || !Inside(u, v, l.size1, guard)) {
      cost += worst;
      continue;
    }
    ++e.valid;
    const Turn turn = TurnAt(h, u, v);
    const cv::Vec2f f = turn(Sample(l.F1, u, v));
    const double r0 = f[0] - l.f0[i][0], r1 = f[1] - l.f0[i][1];
    const double err = std::sqrt(r0 * r0 + r1 * r1);
    cost += Rho(o.loss, k, err);
    if (!jacobian) continue;
    const double w = Weight(o.loss, k, err);
    if (w <= 0) continue;
    // Gradient of F1 at H x (central differences; the guard keeps u +- 1, v +- 1 inside).
    // The turn is held fixed over an iteration (it changes with H far more slowly than F1 does).
    const cv::Vec2f ax = turn((Sample(l.F1, u + 1, v) - Sample(l.F1, u - 1, v)) * 0.5f);
    const cv::Vec2f ay = turn((Sample(l.F1, u, v + 1) - Sample(l.F1, u, v - 1)) * 0.5f);
    // d(H x)/dx: the 2x2 Jacobian of the projective map at the sample.
    const double den = h(2, 0) * x + h(2, 1) * y + h(2, 2);
    const double j00 = (h(0, 0) - u * h(2, 0)) / den, j01 = (h(0, 1) - u * h(2, 1)) / den;
    const double j10 = (h(1, 0) - v * h(2, 0)) / den, j11 = (h(1, 1) - v * h(2, 1)) / den;
    const double un = l.pos_n[i][0], vn = l.pos_n[i][1];
    const double r[2] = {r0, r1};
    for (int c = 0; c < 2; ++c) {
      // ESM: the mean of image0's gradient and that of image1 warped into image0 (chain rule),
      // in normalised coordinates.
      const double gx = 0.5 * (l.g0x[i][c] + ax[c] * j00 + ay[c] * j10) * l.norm;
      const double gy = 0.5 * (l.g0y[i][c] + ax[c] * j01 + ay[c] * j11) * l.norm;
      const double gp = -(gx * un + gy * vn);
      const double J[8] = {gx * un, gx * vn, gx, gy * un, gy * vn, gy, gp * un, gp * vn};
      for (int a = 0; a < 8; ++a) {
        const double wa = w * J[a];
        e.b[a] += wa * r[c];
        for (int bb = a; bb < 8; ++bb) e.A(a, bb) += wa * J[bb];
      }
    }
  }
  if (jacobian)
    for (int a = 0; a < 8; ++a)
      for (int bb = 0; bb < a; ++bb) e.A(a, bb) = e.A(bb, a);
  e.cost = n ? cost / n : 0.0;
  return e;
}

// h composed on the right with the update delta in normalised image0 coordinates.
Homography Update(const Level& l, const Homography& h, const Vec8& d) {
  const Homography to_pixels(l.norm, 0, l.cx, 0, l.norm, l.cy, 0, 0, 1);
  const Homography to_normalised(1.0 / l.norm, 0, -l.cx / l.norm, 0, 1.0 / l.norm, -l.cy / l.norm, 0, 0, 1);
  const Homography g(1 + d[0], d[1], d[2], d[3], 1 + d[4], d[5], d[6], d[7], 1);
  return Normalize(h * to_pixels * g * to_normalised);
}

// Below this (smallest over largest eigenvalue of the scaled normal matrix) the structure leaves a
// combination of the parameters unconstrained: a straight edge, parallel lines. Textured images
// give ~0.2, a single disc ~0.01.
constexpr double kMinConditioning = 1e-4;

// Smallest over largest eigenvalue of the Jacobi-scaled normal matrix (1: perfectly conditioned),
// over its first n parameters (8; 6 for an affine map).
double Conditioning(const Mat8& a, int n) {
  cv::Mat s(n, n, CV_64F);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      const double d = std::sqrt(a(i, i) * a(j, j));
      s.at<double>(i, j) = d > 0 ? a(i, j) / d : 0.0;
    }
  cv::Mat values;
  cv::eigen(s, values);
  const double hi = values.at<double>(0), lo = values.at<double>(n - 1);
  return hi > 0 && std::isfinite(lo) ? std::max(lo, 0.0) / hi : 0.0;
}

bool AllFinite(const Vec8& v) {
  for (int i = 0; i < 8; ++i)
    if (!std::isfinite(v[i])) return false;
  return true;
}

}  // namespace

RefineHomographyResult RefineHomography(const cv::Mat& image0, const cv::Mat& image1, const Homography& H_1_from_0,
                                        const RefineHomographyOptions& options) {
  options.Check();
  Require(!image0.empty() && !image1.empty(), "RefineHomography: empty image");
  RefineHomographyResult res;
  res.H = H_1_from_0;
  if (!IsFinite(H_1_from_0)) {
    res.reason = "the input homography is not finite or singular";
    return res;
  }
  const Homography h_in = Normalize(H_1_from_0);
  res.overlap = OverlapFraction(h_in, image0.size(), image1.size());
  if (res.overlap < options.min_overlap) {
    res.reason = detail::Concat("the images overlap too little under the input H (", res.overlap, " < ",
                                options.min_overlap, ")");
    return res;
  }

  // Finest level first (its features are also the score's), then the coarser ones that fit.
  std::vector<Level> levels;
  levels.push_back(MakeLevel(image0, image1, 1.0, options));
  for (int k = 1; k < options.levels; ++k) {
    const double s = std::ldexp(1.0, -k);
    const int side = static_cast<int>(
        std::floor(s * std::min(std::min(image0.cols, image0.rows), std::min(image1.cols, image1.rows))));
    if (side < options.min_level_side) break;
    levels.push_back(MakeLevel(image0, image1, s, options));
  }
  const int guard = StructureGuard(options.feature_sigma, options.feature_blur);
  const cv::Mat& F0 = levels.front().F0;
  const cv::Mat& F1 = levels.front().F1;

  auto refuse = [&](const std::string& why) {
    res.H = H_1_from_0;
    res.accepted = false;
    res.reason = why;
    if (res.score_before == 0) res.score_before = StructureScore(F0, F1, h_in, guard);
    return res;
  };

  Homography h = h_in;
  for (int li = static_cast<int>(levels.size()) - 1; li >= 0; --li) {
    const Level& l = levels[li];
    const bool finest = li == 0;
    Homography hl = Rescale(h, l.S0, l.S1);
    Evaluation ev = Evaluate(l, hl, options, true);
    if (finest) res.num_samples = ev.valid;
    if (ev.valid < options.min_samples) {
      if (!finest) continue;  // a coarse level may be too small; the finer ones decide
      return refuse(
          detail::Concat("too little structure: ", ev.valid, " usable samples (need ", options.min_samples, ")"));
    }
    if (Conditioning(ev.A, options.affine ? 6 : 8) < kMinConditioning)
      return refuse("degenerate: the structure does not constrain every parameter of the homography");
    double lambda = 1e-3;
    for (int it = 0; it < options.max_iterations; ++it) {
      ++res.iterations;
      Mat8 damped = ev.A;
      for (int a = 0; a < 8; ++a) damped(a, a) += lambda * ev.A(a, a) + 1e-12;
      Vec8 rhs = -ev.b;
      if (options.affine) {  // the perspective parameters of the update stay 0
        for (int a = 6; a < 8; ++a) {
          for (int k = 0; k < 8; ++k) damped(a, k) = damped(k, a) = 0;
          damped(a, a) = 1, rhs[a] = 0;
        }
      }
      Vec8 d;
      if (!cv::solve(damped, rhs, d, cv::DECOMP_CHOLESKY) || !AllFinite(d)) {
        return refuse("degenerate: the normal equations cannot be solved");
      }
      const Homography candidate = Update(l, hl, d);
      if (!IsFinite(candidate)) {
        lambda *= 10;
        if (lambda > 1e4) break;
        continue;
      }
      const Evaluation ec = Evaluate(l, candidate, options, false);
      if (ec.cost < ev.cost && ec.valid >= options.min_samples / 2) {
        const double step = CornerShift(hl, candidate, l.size0);
        hl = candidate;
        ev = Evaluate(l, hl, options, true);
        lambda = std::max(lambda * 0.1, 1e-7);
        if (step < options.converge_px) break;
      } else {
        lambda *= 10;
        if (lambda > 1e4) break;  // no descent direction left: converged
      }
    }
    h = Rescale(hl, Invert(l.S0), Invert(l.S1));
    if (finest) res.num_samples = ev.valid;
  }

  if (!IsFinite(h)) return refuse("the refined homography is not finite");
  res.update_px = CornerShift(h_in, h, image0.size());
  if (!std::isfinite(res.update_px)) return refuse("the refined homography is not finite");
  const double overlap_after = OverlapFraction(h, image0.size(), image1.size());
  // Both scores over the pixels that overlap under both homographies.
  const std::vector<double> scores = StructureScores(F0, F1, {h_in, h}, guard, nullptr);
  res.score_before = scores[0];
  res.score_after = scores[1];
  if (res.update_px > options.max_update_px)
    return refuse(
        detail::Concat("the refinement moved the corners by ", res.update_px, " px (max ", options.max_update_px, ")"));
  if (overlap_after < options.min_overlap)
    return refuse(detail::Concat("the images overlap too little under the refined H (", overlap_after, " < ",
                                 options.min_overlap, ")"));
  if (res.score_after < res.score_before + options.min_gain) {
    res.no_gain = true;
    return refuse(detail::Concat("the refined H does not score better (NCC ", res.score_after, " vs ", res.score_before,
                                 " for the input, margin ", options.min_gain, ")"));
  }
  if (res.score_after < options.min_score)
    return refuse(detail::Concat("the structure barely correlates (NCC ", res.score_after, " < ", options.min_score,
                                 "): the images may not show the same scene"));
  res.H = h;
  res.accepted = true;
  res.reason.clear();
  return res;
}

}  // namespace mapglue
