#include "mapglue/features/refine_points.h"

#include <algorithm>
#include <cmath>

namespace mapglue {

namespace {

// SampleDescriptors' convention (features/superpoint.h): cell c of an n-cell row is read at
// network pixel 3.5 + c (8 n - 4.5) / (n - 1).
double CellToPixel(double c, int n) {
  return n > 1 ? 3.5 + c * (8.0 * n - 4.5) / (n - 1) : 3.5;
}
double PixelToCell(double px, int n) {
  return n > 1 ? (px - 3.5) * (n - 1) / (8.0 * n - 4.5) : 0.0;
}

// Vertex of the parabola through (-1, l), (0, c), (1, r) into *offset, for a maximum at the
// centre; false when the three are not curved down (no clear peak).
bool ParabolaOffset(double l, double c, double r, double* offset) {
  const double curvature = l - 2 * c + r;
  if (!(curvature < -1e-9)) return false;
  *offset = std::clamp(0.5 * (l - r) / curvature, -0.5, 0.5);
  return true;
}

}  // namespace

PointRefinementStats RefineMatchPoints(const Features& f0, const Features& f1, const Matches& m,
                                       std::vector<cv::Point2f>* points1, double max_move_cells) {
  PointRefinementStats stats;
  const int w = f1.cells.width, h = f1.cells.height;
  if (f1.dense.empty() || w < 3 || h < 3 || f0.binary() || f0.descriptors.cols != f1.dense.cols ||
      points1->size() != m.size())
    return stats;
  const int dim = f1.dense.cols;
  auto similarity = [&](const float* d0, int cx, int cy) {
    const float* d1 = f1.dense.ptr<float>(cy * w + cx);
    double s = 0;
    for (int k = 0; k < dim; ++k) s += static_cast<double>(d0[k]) * d1[k];
    return s;
  };
  double moved = 0;
  for (size_t i = 0; i < m.size(); ++i) {
    const float* d0 = f0.descriptors.ptr<float>(m.indices0[i]);
    cv::Point2f& p = (*points1)[i];
    // Image pixel -> network pixel -> cell coordinates.
    const double qx = (p.x + 0.5) * f1.dense_scale.x - 0.5, qy = (p.y + 0.5) * f1.dense_scale.y - 0.5;
    const double ux = PixelToCell(qx, w), uy = PixelToCell(qy, h);
    int cx = std::clamp(static_cast<int>(std::lround(ux)), 1, w - 2);
    int cy = std::clamp(static_cast<int>(std::lround(uy)), 1, h - 2);
    // The best of the 3 x 3 cells (the centre on ties), then its neighbours for the parabolas.
    double best = similarity(d0, cx, cy);
    int bx = cx, by = cy;
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        const double s = similarity(d0, cx + dx, cy + dy);
        if (s > best) best = s, bx = cx + dx, by = cy + dy;
      }
    bx = std::clamp(bx, 1, w - 2), by = std::clamp(by, 1, h - 2);
    const double c = similarity(d0, bx, by);
    double ox = 0, oy = 0;
    if (!ParabolaOffset(similarity(d0, bx - 1, by), c, similarity(d0, bx + 1, by), &ox) ||
        !ParabolaOffset(similarity(d0, bx, by - 1), c, similarity(d0, bx, by + 1), &oy))
      continue;  // no clear peak: the point stays
    double vx = bx + ox, vy = by + oy;
    const double move = std::hypot(vx - ux, vy - uy);
    if (move > max_move_cells) {  // pulled back onto the allowed circle around the point
      vx = ux + (vx - ux) * max_move_cells / move;
      vy = uy + (vy - uy) * max_move_cells / move;
    }
    const cv::Point2f refined(static_cast<float>((CellToPixel(vx, w) + 0.5) / f1.dense_scale.x - 0.5),
                              static_cast<float>((CellToPixel(vy, h) + 0.5) / f1.dense_scale.y - 0.5));
    const double d = std::hypot(refined.x - p.x, refined.y - p.y);
    if (d > 1e-3) ++stats.refined, moved += d;
    p = refined;
  }
  if (stats.refined > 0) stats.mean_move = moved / stats.refined;
  return stats;
}

}  // namespace mapglue
