#include "mapglue/annotate/refine.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/geometry/estimator.h"

namespace mapglue {

RefineMethod ParseRefineMethod(const std::string& name) {
  if (name == "dense") return RefineMethod::kDense;
  if (name == "patches") return RefineMethod::kPatches;
  Fail("refine method must be dense or patches, got '", name, "'");
}

std::string RefineMethodName(RefineMethod method) {
  return method == RefineMethod::kDense ? "dense" : "patches";
}

RefineHomographyOptions DenseTileOptions(const RefineOptions& options) {
  RefineHomographyOptions o;
  o.feature_sigma = options.feature_sigma;
  o.feature_blur = options.feature_blur;
  o.max_update_px = options.search_radius;
  return o;
}

void RefineOptions::Check() const {
  Require(patch_size >= 16, "refine: patch size must be >= 16 px, got ", patch_size);
  Require(patch_step >= 1, "refine: patch step must be >= 1 px, got ", patch_step);
  Require(search_radius >= 1, "refine: search radius must be >= 1 px, got ", search_radius);
  Require(max_iterations >= 1, "refine: iterations must be >= 1, got ", max_iterations);
  Require(converge_px > 0, "refine: convergence threshold must be > 0 px, got ", converge_px);
  Require(min_score > -1 && min_score < 1, "refine: min score must be in (-1, 1), got ", min_score);
  Require(min_structure >= 0, "refine: min structure must be >= 0, got ", min_structure);
  Require(feature_sigma > 0, "refine: feature sigma must be > 0, got ", feature_sigma);
  Require(feature_blur >= 0, "refine: feature blur must be >= 0, got ", feature_blur);
  Require(ransac_threshold > 0, "refine: RANSAC threshold must be > 0 px, got ", ransac_threshold);
  Require(min_matches >= 4, "refine: min matches must be >= 4, got ", min_matches);
}

namespace {

// Offset of the vertex of the parabola through (-1, l), (0, c), (1, r), within [-0.5, 0.5].
double ParabolaPeak(double l, double c, double r) {
  const double denom = l - 2 * c + r;
  if (std::abs(denom) < 1e-12) return 0.0;
  return std::clamp(0.5 * (l - r) / denom, -0.5, 0.5);
}

}  // namespace

std::vector<PatchMatch> MatchPatches(const cv::Mat& L, const cv::Mat& R, const Homography& H_R_from_L,
                                     const RefineOptions& options) {
  options.Check();
  Require(!L.empty() && !R.empty(), "MatchPatches: empty tile");
  const int P = options.patch_size, r = options.search_radius;
  cv::Mat warped, valid;
  const cv::Mat h(H_R_from_L);
  cv::warpPerspective(R, warped, h, L.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT);
  cv::warpPerspective(cv::Mat(R.size(), CV_8U, cv::Scalar(255)), valid, h, L.size(),
                      cv::INTER_NEAREST | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT);
  // The border of the warp is an artificial edge: keep the search clear of it.
  const int guard = StructureGuard(options.feature_sigma, options.feature_blur) + 1;
  cv::erode(valid, valid, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * guard + 1, 2 * guard + 1)));
  const cv::Mat fl = StructureFeatures(L, options.feature_sigma, options.feature_blur);
  const cv::Mat fr = StructureFeatures(warped, options.feature_sigma, options.feature_blur);

  auto grid = [&](int extent) {
    std::vector<int> starts;  // template top-left coordinates
    const int lo = r, hi = extent - r - P;
    if (hi < lo) return starts;
    const int n = (hi - lo) / options.patch_step + 1;
    const int offset = lo + (hi - lo - (n - 1) * options.patch_step) / 2;
    for (int i = 0; i < n; ++i) starts.push_back(offset + i * options.patch_step);
    return starts;
  };
  std::vector<PatchMatch> out;
  const auto xs = grid(L.cols), ys = grid(L.rows);
  cv::Mat result;
  for (int ty : ys) {
    for (int tx : xs) {
      const cv::Rect search(tx - r, ty - r, P + 2 * r, P + 2 * r);
      if (cv::countNonZero(valid(search)) != search.area()) continue;
      const cv::Mat templ = fl(cv::Rect(tx, ty, P, P));
      cv::Scalar mean, stddev;
      cv::meanStdDev(templ, mean, stddev);
      if (std::sqrt(stddev[0] * stddev[0] + stddev[1] * stddev[1]) < options.min_structure) continue;
      PatchMatch pm;
      pm.src = {tx + (P - 1) / 2.0, ty + (P - 1) / 2.0};
      pm.residual = std::numeric_limits<double>::infinity();
      cv::matchTemplate(fr(search), templ, result, cv::TM_CCOEFF_NORMED);
      double best = 0;
      cv::Point at;
      cv::minMaxLoc(result, nullptr, &best, nullptr, &at);
      pm.score = std::isfinite(best) ? best : -1.0;
      const bool interior = at.x > 0 && at.y > 0 && at.x < 2 * r && at.y < 2 * r;
      double dx = at.x - r, dy = at.y - r;
      if (interior) {
        dx += ParabolaPeak(result.at<float>(at.y, at.x - 1), best, result.at<float>(at.y, at.x + 1));
        dy += ParabolaPeak(result.at<float>(at.y - 1, at.x), best, result.at<float>(at.y + 1, at.x));
      }
      pm.shift = {dx, dy};
      pm.ref = Project(H_R_from_L, pm.src + pm.shift);
      pm.found = interior && pm.score >= options.min_score;
      out.push_back(pm);
    }
  }
  return out;
}

namespace {

// The dense method: alignment passes from the last result until one moves the corners less than
// converge_px, refuses for want of gain (the optimum is reached), or the passes run out.
RefineResult RefineTileDense(const cv::Mat& L, const cv::Mat& R, const Homography& H_R_from_L,
                             const RefineOptions& options) {
  RefineResult res;
  res.H = H_R_from_L;
  const RefineHomographyOptions dense = DenseTileOptions(options);
  Homography H = H_R_from_L;
  for (int pass = 0; pass < options.max_iterations; ++pass) {
    const RefineHomographyResult r = RefineHomography(L, R, H, dense);
    res.iterations = pass + 1;
    if (pass == 0) res.score_before = res.score_after = r.score_before;  // the input's, until a pass is kept
    res.num_samples = r.num_samples;
    if (!r.accepted) {
      if (r.no_gain) break;  // nothing scores better than H: it is at the optimum
      res.failure = "dense alignment refused: " + r.reason;
      return res;
    }
    res.last_update_px = r.update_px;
    res.score_after = r.score_after;
    H = r.H;
    if (r.update_px < options.converge_px) break;
  }
  res.total_update_px = CornerShift(H_R_from_L, H, L.size());
  if (res.total_update_px > options.search_radius) {
    res.failure = cv::format("the alignment moved the tile corners by %.1f px in all (limit %d px)",
                             res.total_update_px, options.search_radius);
    return res;
  }
  res.H = H;
  res.success = true;
  return res;
}

}  // namespace

RefineResult RefineTile(const cv::Mat& L, const cv::Mat& R, const Homography& H_R_from_L,
                        const RefineOptions& options) {
  options.Check();
  if (options.method == RefineMethod::kDense) return RefineTileDense(L, R, H_R_from_L, options);
  RefineResult res;
  res.H = H_R_from_L;
  Homography H = H_R_from_L;
  std::vector<PatchMatch> matches;
  for (int it = 0; it < options.max_iterations; ++it) {
    matches = MatchPatches(L, R, H, options);
    res.num_patches = static_cast<int>(matches.size());
    std::vector<cv::Point2f> predicted, found, src;
    std::vector<int> which;
    for (int i = 0; i < static_cast<int>(matches.size()); ++i) {
      if (!matches[i].found) continue;
      const cv::Point2d p = Project(H, matches[i].src);
      predicted.emplace_back(static_cast<float>(p.x), static_cast<float>(p.y));
      found.emplace_back(static_cast<float>(matches[i].ref.x), static_cast<float>(matches[i].ref.y));
      src.emplace_back(static_cast<float>(matches[i].src.x), static_cast<float>(matches[i].src.y));
      which.push_back(i);
    }
    res.iterations = it + 1;
    res.num_matches = static_cast<int>(which.size());
    if (res.num_matches < options.min_matches) {
      res.failure = detail::Concat("only ", res.num_matches, " of ", matches.size(), " patches matched (need ",
                                   options.min_matches, ")");
      res.matches = matches;
      return res;
    }
    Homography next;
    std::vector<uchar> mask;
    if (options.affine_correction) {
      cv::Mat a = cv::estimateAffine2D(predicted, found, mask, cv::RANSAC, options.ransac_threshold, 2000, 0.999, 10);
      if (a.empty()) {
        res.failure = "no affine correction fits the patch matches";
        res.matches = matches;
        return res;
      }
      Homography c = Homography::eye();
      for (int i = 0; i < 2; ++i)
        for (int j = 0; j < 3; ++j) c(i, j) = a.at<double>(i, j);
      next = Normalize(c * H);
    } else {
      RansacOptions ransac;
      ransac.threshold = options.ransac_threshold;
      const HomographyResult hr = EstimateHomography(src, found, ransac);
      if (!hr.success) {
        res.failure = "no homography fits the patch matches (" + hr.failure + ")";
        res.matches = matches;
        return res;
      }
      next = hr.H;
      mask.assign(hr.inliers.begin(), hr.inliers.end());
      std::vector<cv::Point2f> s, d;
      for (size_t i = 0; i < mask.size(); ++i)
        if (mask[i]) {
          s.push_back(src[i]);
          d.push_back(found[i]);
        }
      cv::Mat refit = cv::findHomography(s, d, 0);
      if (!refit.empty() && IsFinite(Homography(refit.ptr<double>())))
        next = Normalize(Homography(refit.ptr<double>()));
    }
    if (!IsFinite(next)) {
      res.failure = "the re-estimated homography is degenerate";
      res.matches = matches;
      return res;
    }
    res.last_update_px = CornerShift(H, next, L.size());
    H = next;
    for (auto& m : matches) m.inlier = false;
    for (size_t i = 0; i < which.size(); ++i) matches[which[i]].inlier = mask[i] != 0;
    if (res.last_update_px < options.converge_px) break;
  }
  double sum2 = 0;
  res.num_inliers = 0;
  for (auto& m : matches) {
    m.residual = m.found ? cv::norm(Project(H, m.src) - m.ref) : std::numeric_limits<double>::infinity();
    if (!m.inlier) continue;
    ++res.num_inliers;
    sum2 += m.residual * m.residual;
  }
  res.residual_rms_px = res.num_inliers ? std::sqrt(sum2 / res.num_inliers) : 0.0;
  res.H = H;
  res.total_update_px = CornerShift(H_R_from_L, H, L.size());
  res.matches = matches;
  res.success = true;
  return res;
}

}  // namespace mapglue
