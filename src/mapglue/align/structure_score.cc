// The structure scores of align/refine_homography.h (StructureScores, StructureScore) and the
// translation search built on them (BestShift).
#include <algorithm>
#include <cmath>
#include <limits>
#include <mutex>
#include <opencv2/core.hpp>
#include <vector>

#include "mapglue/align/field_sampling.h"
#include "mapglue/align/refine_homography.h"
#include "mapglue/align/structure.h"
#include "mapglue/core/error.h"

namespace mapglue {

using namespace field;  // ProjectFront, Inside, Sample, TurnAt

std::vector<double> StructureScores(const cv::Mat& F0, const cv::Mat& F1, const std::vector<Homography>& hs, int guard,
                                    int* count, const cv::Mat& valid0, const cv::Mat& valid1) {
  Require(F0.type() == CV_32FC2 && F1.type() == CV_32FC2, "StructureScore: expected CV_32FC2 feature fields");
  Require(valid0.empty() || (valid0.type() == CV_8UC1 && valid0.size() == F0.size()),
          "StructureScore: valid0 must be CV_8UC1 of the field's size");
  Require(valid1.empty() || (valid1.type() == CV_8UC1 && valid1.size() == F1.size()),
          "StructureScore: valid1 must be CV_8UC1 of the field's size");
  const int m = static_cast<int>(hs.size());
  std::vector<double> scores(m, 0.0);
  if (count) *count = 0;
  for (const auto& h : hs)
    if (!IsFinite(h)) return scores;
  std::vector<Homography> hn;
  for (const auto& h : hs) hn.push_back(Normalize(h));
  // Per h: sum a, sum b (per channel), sum aa, bb, ab (both channels); then the pixel count.
  struct Sums {
    std::vector<double> v;
    long long n = 0;
  };
  const int per = 7;
  Sums total;
  total.v.assign(per * m, 0.0);
  std::mutex lock;
  const double g = std::max(guard, 1);  // bilinear sampling needs u <= cols - 2
  cv::parallel_for_(cv::Range(0, F0.rows), [&](const cv::Range& rows) {
    Sums part;
    part.v.assign(per * m, 0.0);
    std::vector<cv::Vec2f> b(m);
    for (int y = rows.start; y < rows.end; ++y) {
      const cv::Vec2f* a = F0.ptr<cv::Vec2f>(y);
      const uint8_t* data0 = valid0.empty() ? nullptr : valid0.ptr<uint8_t>(y);
      for (int x = 0; x < F0.cols; ++x) {
        bool ok = !data0 || data0[x];
        for (int j = 0; j < m && ok; ++j) {
          double u, v;
          ok = ProjectFront(hn[j], x, y, &u, &v) && Inside(u, v, F1.size(), g) &&
               (valid1.empty() || valid1.at<uint8_t>(static_cast<int>(std::lround(v)), static_cast<int>(std::lround(u))));
          if (ok) b[j] = TurnAt(hn[j], u, v)(Sample(F1, u, v));
        }
        if (!ok) continue;
        ++part.n;
        for (int j = 0; j < m; ++j) {
          double* s = &part.v[per * j];
          s[0] += a[x][0];
          s[1] += a[x][1];
          s[2] += b[j][0];
          s[3] += b[j][1];
          s[4] += a[x][0] * a[x][0] + a[x][1] * a[x][1];
          s[5] += b[j][0] * b[j][0] + b[j][1] * b[j][1];
          s[6] += a[x][0] * b[j][0] + a[x][1] * b[j][1];
        }
      }
    }
    std::lock_guard<std::mutex> hold(lock);
    for (size_t i = 0; i < total.v.size(); ++i) total.v[i] += part.v[i];
    total.n += part.n;
  });
  if (count) *count = static_cast<int>(std::min<long long>(total.n, std::numeric_limits<int>::max()));
  if (total.n < 16) return scores;
  const double n = static_cast<double>(total.n);
  for (int j = 0; j < m; ++j) {
    const double* s = &total.v[per * j];
    // Zero-mean per channel, one correlation over both channels.
    const double caa = s[4] - (s[0] * s[0] + s[1] * s[1]) / n;
    const double cbb = s[5] - (s[2] * s[2] + s[3] * s[3]) / n;
    const double cab = s[6] - (s[0] * s[2] + s[1] * s[3]) / n;
    const double den = std::sqrt(std::max(caa, 0.0) * std::max(cbb, 0.0));
    scores[j] = den > 1e-12 ? cab / den : 0.0;
  }
  return scores;
}

double StructureScore(const cv::Mat& F0, const cv::Mat& F1, const Homography& H_1_from_0, int guard, int* count,
                      const cv::Mat& valid0, const cv::Mat& valid1) {
  return StructureScores(F0, F1, {H_1_from_0}, guard, count, valid0, valid1)[0];
}

cv::Point2d BestShift(const cv::Mat& image0, const cv::Mat& image1, const Homography& H_1_from_0, int radius) {
  Require(!image0.empty() && !image1.empty(), "BestShift: empty image");
  Require(radius >= 1, "BestShift: radius must be >= 1, got ", radius);
  const RefineHomographyOptions features;  // the refinement's feature parameters
  const double sigma = features.feature_sigma, blur = features.feature_blur;
  const cv::Mat f0 = StructureFeatures(image0, sigma, blur), f1 = StructureFeatures(image1, sigma, blur);
  const int side = 2 * radius + 1;
  std::vector<Homography> hs;
  for (int dy = -radius; dy <= radius; ++dy)
    for (int dx = -radius; dx <= radius; ++dx) hs.push_back(Translation(dx, dy) * H_1_from_0);
  const std::vector<double> s = StructureScores(f0, f1, hs, StructureGuard(sigma, blur));
  const int best = static_cast<int>(std::max_element(s.begin(), s.end()) - s.begin());
  if (!(s[best] > 0)) return {0, 0};
  const int bx = best % side, by = best / side;
  // Vertex of the parabola through (-1, a), (0, b), (1, c); 0 at the edge or without a peak.
  const auto vertex = [](double a, double b, double c) {
    const double d = a - 2 * b + c;
    return d < 0 ? std::clamp(0.5 * (a - c) / d, -0.5, 0.5) : 0.0;
  };
  const auto at = [&](int x, int y) { return s[y * side + x]; };
  const double fx = bx > 0 && bx < side - 1 ? vertex(at(bx - 1, by), at(bx, by), at(bx + 1, by)) : 0.0;
  const double fy = by > 0 && by < side - 1 ? vertex(at(bx, by - 1), at(bx, by), at(bx, by + 1)) : 0.0;
  return {bx - radius + fx, by - radius + fy};
}

}  // namespace mapglue
