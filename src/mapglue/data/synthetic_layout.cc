// The vector layout of a synthetic scene: a street grid and through roads, rivers and lakes,
// vegetation and building lots (see synthetic_layout.h).
#include "mapglue/data/synthetic_layout.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <random>

namespace mapglue::synthetic {
namespace {

// Platform-independent draws from one mt19937_64.
class Random {
 public:
  explicit Random(uint64_t seed) : engine_(seed) {}
  double Uniform(double lo = 0, double hi = 1) { return lo + (hi - lo) * ((engine_() >> 11) * 0x1.0p-53); }
  int Int(int lo, int hi) { return lo + static_cast<int>(engine_() % static_cast<uint64_t>(hi - lo + 1)); }
  bool Chance(double p) { return Uniform() < p; }
  uint64_t Next() { return engine_(); }

 private:
  std::mt19937_64 engine_;
};

// A straight grid road: x = a + b * y for vertical lines, y = a + b * x for horizontal ones.
struct GridLine {
  double a = 0, b = 0;
  float width = 8;
  bool major = false;
};

std::vector<GridLine> MakeGridLines(Random& rnd, int extent, int across) {
  const double spacing = rnd.Uniform(110, 170);
  const double max_slope = std::min(0.06, 0.25 * spacing / across);
  std::vector<GridLine> lines;
  double pos = -rnd.Uniform(0.3, 1.0) * spacing;
  for (;;) {
    GridLine line;
    line.b = rnd.Uniform(-max_slope, max_slope);
    line.a = pos - line.b * across / 2;
    line.major = rnd.Chance(0.25);
    line.width = F(line.major ? rnd.Uniform(11, 15) : rnd.Uniform(6, 9));
    lines.push_back(line);
    if (pos > extent) break;
    pos += spacing * rnd.Uniform(0.7, 1.3);
  }
  return lines;
}

cv::Point2f Intersect(const GridLine& v, const GridLine& h) {
  const double x = (v.a + v.b * h.a) / (1 - v.b * h.b);
  return {F(x), F(h.a + h.b * x)};
}

// A smooth closed blob: a circle with a few low harmonics on its radius.
Polyline Blob(Random& rnd, cv::Point2f centre, double radius) {
  std::array<double, 3> amp, phase;
  for (int k = 0; k < 3; ++k) amp[k] = rnd.Uniform(0, 0.16), phase[k] = rnd.Uniform(0, 2 * kPi);
  Polyline out;
  for (int i = 0; i < 64; ++i) {
    const double t = 2 * kPi * i / 64;
    double r = 1;
    for (int k = 0; k < 3; ++k) r += amp[k] * std::sin((k + 2) * t + phase[k]);
    out.emplace_back(centre.x + F(radius * r * std::cos(t)), centre.y + F(radius * r * std::sin(t)));
  }
  return out;
}

// A point on the border of the image (slightly outside), on side 0..3 (top, right, bottom, left).
cv::Point2f BorderPoint(Random& rnd, cv::Size size, int side) {
  const float w = F(size.width), h = F(size.height);
  const float t = F(rnd.Uniform(0.1, 0.9));
  switch (side) {
    case 0: return {t * w, -20.f};
    case 1: return {w + 20, t * h};
    case 2: return {t * w, h + 20};
    default: return {-20.f, t * h};
  }
}

// From one border to another, along a straight line with sinusoidal meanders of the given amplitudes
// (relative to its length).
Polyline Meander(Random& rnd, cv::Size size, double amp1, double amp2) {
  const int side = rnd.Int(0, 3);
  const cv::Point2f a = BorderPoint(rnd, size, side), b = BorderPoint(rnd, size, (side + rnd.Int(1, 3)) % 4);
  const cv::Point2f d = b - a;
  const double len = std::max(1.0, static_cast<double>(std::hypot(d.x, d.y)));
  const cv::Point2f n(-d.y / F(len), d.x / F(len));
  const double a1 = amp1 * rnd.Uniform(0.3, 1) * len, f1 = rnd.Uniform(0.5, 1.5),
               p1 = rnd.Uniform(0, 2 * kPi);
  const double a2 = amp2 * rnd.Uniform(0.3, 1) * len, f2 = rnd.Uniform(2, 4), p2 = rnd.Uniform(0, 2 * kPi);
  const int steps = std::max(16, static_cast<int>(len / 8));
  Polyline out;
  for (int i = 0; i <= steps; ++i) {
    const double t = static_cast<double>(i) / steps;
    const double off = (a1 * std::sin(2 * kPi * f1 * t + p1) + a2 * std::sin(2 * kPi * f2 * t + p2)) *
                       std::sin(kPi * t);  // ends stay on the border
    out.push_back(a + F(t) * d + F(off) * n);
  }
  return out;
}

// Where buildings must not go: roads, water and vegetation, with a margin.
cv::Mat BlockedMask(const Layout& layout, cv::Size size) {
  cv::Mat mask(size, CV_8U, cv::Scalar(0));
  for (const auto& r : layout.roads) Stroke(mask, r.points, 255, r.width + 6);
  for (const auto& r : layout.rivers) Stroke(mask, r.points, 255, r.width + 6);
  for (const auto& l : layout.lakes) Fill(mask, l, 255), Stroke(mask, l, 255, 6);
  for (const auto& p : layout.patches) Fill(mask, p.outline, 255);
  return mask;
}

bool Blocked(const cv::Mat& mask, const Quad& q) {
  const double len = std::max(cv::norm(q[1] - q[0]), cv::norm(q[3] - q[0]));
  const int n = 2 + static_cast<int>(len / 5);
  bool inside = false;
  for (int i = 0; i <= n; ++i) {
    for (int j = 0; j <= n; ++j) {
      const cv::Point p = Bilinear(q, static_cast<double>(i) / n, static_cast<double>(j) / n);
      if (p.x < 0 || p.y < 0 || p.x >= mask.cols || p.y >= mask.rows) continue;
      if (mask.at<uchar>(p)) return true;
      inside = true;
    }
  }
  return !inside;
}

// Lots of buildings in a block (`q` is the usable area, w x h px), aligned with its streets.
void FillBlock(Random& rnd, const Quad& q, double w, double h, const cv::Mat& blocked, double fill,
               std::vector<Building>* out) {
  const bool industrial = rnd.Chance(0.15);
  const double lot_w = industrial ? rnd.Uniform(40, 75) : rnd.Uniform(16, 32);
  const double lot_h = industrial ? rnd.Uniform(40, 75) : rnd.Uniform(18, 34);
  const int nu = std::max(1, cvRound(w / lot_w)), nv = std::max(1, cvRound(h / lot_h));
  const double gap = 1.5;
  for (int iu = 0; iu < nu; ++iu) {
    for (int iv = 0; iv < nv; ++iv) {
      if (!rnd.Chance(fill)) continue;
      const double lw = w / nu - 2 * gap, lh = h / nv - 2 * gap;
      if (lw < 5 || lh < 5) continue;
      double bw = lw * rnd.Uniform(0.55, 0.95), bh = lh * rnd.Uniform(0.55, 0.95);
      const double cx = w * iu / nu + gap + bw / 2 + rnd.Uniform(0, lw - bw);
      const double cy = h * iv / nv + gap + bh / 2 + rnd.Uniform(0, lh - bh);
      double angle = 0;
      if (rnd.Chance(0.12)) angle = rnd.Uniform(-0.5, 0.5), bw *= 0.7, bh *= 0.7;
      const double c = std::cos(angle), s = std::sin(angle);
      Building b;
      const double dx[4] = {-1, 1, 1, -1}, dy[4] = {-1, -1, 1, 1};
      for (int k = 0; k < 4; ++k) {
        const double x = cx + (c * dx[k] * bw - s * dy[k] * bh) / 2,
                     y = cy + (s * dx[k] * bw + c * dy[k] * bh) / 2;
        b.corners[k] = Bilinear(q, x / w, y / h);
      }
      if (Blocked(blocked, b.corners)) continue;
      b.roof = rnd.Int(0, 1 << 20);
      b.gable = !industrial && rnd.Chance(0.6);
      b.height = F(industrial ? rnd.Uniform(3, 7) : rnd.Uniform(2, 4.5));
      out->push_back(b);
    }
  }
}

Polyline Jagged(Random& rnd, const Quad& q, double jitter) {
  Polyline out;
  for (int k = 0; k < 4; ++k) {
    const cv::Point2f a = q[k], b = q[(k + 1) % 4];
    const int n = std::max(1, static_cast<int>(cv::norm(b - a) / 10));
    for (int i = 0; i < n; ++i) {
      const float t = F(i) / n;
      out.push_back(a + t * (b - a) +
                    cv::Point2f{F(rnd.Uniform(-jitter, jitter)), F(rnd.Uniform(-jitter, jitter))});
    }
  }
  return out;
}

void AddRoads(Random& rnd, cv::Size size, const std::vector<GridLine>& vlines,
              const std::vector<GridLine>& hlines, Layout* layout) {
  const float w = F(size.width), h = F(size.height);
  for (const auto& l : vlines) {
    layout->roads.push_back(
        {{{F(l.a - l.b * 20), -20.f}, {F(l.a + l.b * (h + 20)), h + 20}}, l.width, l.major});
  }
  for (const auto& l : hlines) {
    layout->roads.push_back(
        {{{-20.f, F(l.a - l.b * 20)}, {w + 20, F(l.a + l.b * (w + 20))}}, l.width, l.major});
  }
  const int extra = rnd.Int(1, 2 + static_cast<int>(std::min(w, h) / 600));
  for (int i = 0; i < extra; ++i) {
    const bool major = rnd.Chance(0.4);
    layout->roads.push_back(
        {Meander(rnd, size, 0.12, 0.0), F(major ? rnd.Uniform(10, 14) : rnd.Uniform(6, 9)), major});
  }
}

// A river, lakes, or both.
void AddWater(Random& rnd, cv::Size size, Layout* layout) {
  const bool river = rnd.Chance(0.6);
  if (river) layout->rivers.push_back({Meander(rnd, size, 0.12, 0.03), F(rnd.Uniform(14, 28)), false});
  const int lakes = river ? rnd.Int(0, 1) : rnd.Int(1, 2);
  const double w = size.width, h = size.height;
  for (int i = 0; i < lakes; ++i) {
    const cv::Point2f c{F(rnd.Uniform(0.15, 0.85) * w), F(rnd.Uniform(0.15, 0.85) * h)};
    layout->lakes.push_back(Blob(rnd, c, std::clamp(rnd.Uniform(0.07, 0.16) * std::min(w, h), 15.0, 250.0)));
  }
}

// The usable part of a block (w x h px) between its four streets.
struct Block {
  Quad q;
  double w = 0, h = 0, fill = 0.85;
};

std::optional<Block> InsetCell(const GridLine& left, const GridLine& right, const GridLine& top,
                               const GridLine& bottom) {
  const Quad cell{Intersect(left, top), Intersect(right, top), Intersect(right, bottom),
                  Intersect(left, bottom)};
  const double cw = (cv::norm(cell[1] - cell[0]) + cv::norm(cell[2] - cell[3])) / 2;
  const double ch = (cv::norm(cell[3] - cell[0]) + cv::norm(cell[2] - cell[1])) / 2;
  const double u0 = (left.width / 2 + 5) / cw, u1 = 1 - (right.width / 2 + 5) / cw;
  const double v0 = (top.width / 2 + 5) / ch, v1 = 1 - (bottom.width / 2 + 5) / ch;
  if (u1 - u0 < 0.2 || v1 - v0 < 0.2) return std::nullopt;
  const Quad q{Bilinear(cell, u0, v0), Bilinear(cell, u1, v0), Bilinear(cell, u1, v1),
               Bilinear(cell, u0, v1)};
  return Block{q, (u1 - u0) * cw, (v1 - v0) * ch};
}

// Decides what covers a block: buildings (queued in `built`), park, fields, forest or bare land.
void AddCover(Random& rnd, const Block& block, double p_built, Layout* layout, std::vector<Block>* built) {
  const Quad& q = block.q;
  const double r = rnd.Uniform(), rest = (r - p_built) / (1 - p_built);
  if (r < p_built) {
    built->push_back(block);
  } else if (rest < 0.2) {
    layout->patches.push_back({Jagged(rnd, q, 0), Cover::kPark, 0, rnd.Int(0, 2)});
  } else if (rest < 0.55) {
    // One to three fields side by side, each with its own crop and furrow direction.
    const int n = rnd.Int(1, 3);
    const float base = std::atan2(q[1].y - q[0].y, q[1].x - q[0].x);
    for (int k = 0; k < n; ++k) {
      const double a = static_cast<double>(k) / n, b = static_cast<double>(k + 1) / n - 2.0 / block.w;
      const Quad f{Bilinear(q, a, 0), Bilinear(q, b, 0), Bilinear(q, b, 1), Bilinear(q, a, 1)};
      const float angle = base + (rnd.Chance(0.5) ? F(kPi / 2) : 0.f);
      layout->patches.push_back({Jagged(rnd, f, 0), Cover::kField, angle, rnd.Int(0, 3)});
    }
  } else if (rest < 0.85) {
    layout->patches.push_back({Jagged(rnd, q, 4), Cover::kForest, 0, 0});
  } else {
    // Bare land, sometimes with a copse, and a few farm buildings.
    if (rnd.Chance(0.5)) {
      const double u = rnd.Uniform(0.3, 0.7), v = rnd.Uniform(0.3, 0.7);
      const cv::Point2f c = Bilinear(q, u, v);
      const Cover cover = rnd.Chance(0.5) ? Cover::kForest : Cover::kPark;
      layout->patches.push_back({Blob(rnd, c, 0.25 * std::min(block.w, block.h)), cover, 0, rnd.Int(0, 2)});
    }
    built->push_back({q, block.w, block.h, 0.15});
  }
}

}  // namespace

Layout MakeLayout(cv::Size size, uint64_t seed) {
  Random rnd(seed);
  Layout layout;
  layout.texture_seed = rnd.Next();
  const std::vector<GridLine> vlines = MakeGridLines(rnd, size.width, size.height);
  const std::vector<GridLine> hlines = MakeGridLines(rnd, size.height, size.width);
  AddRoads(rnd, size, vlines, hlines, &layout);
  AddWater(rnd, size, &layout);
  // Built up near a town centre, vegetation or bare land further away.
  const cv::Point2f town{F(rnd.Uniform(0.2, 0.8) * size.width), F(rnd.Uniform(0.2, 0.8) * size.height)};
  const double sigma = rnd.Uniform(0.35, 0.6) * std::hypot(size.width, size.height);
  std::vector<Block> built;
  for (size_t i = 0; i + 1 < vlines.size(); ++i) {
    for (size_t j = 0; j + 1 < hlines.size(); ++j) {
      const std::optional<Block> block = InsetCell(vlines[i], vlines[i + 1], hlines[j], hlines[j + 1]);
      if (!block) continue;
      const double d = cv::norm(Bilinear(block->q, 0.5, 0.5) - town);
      AddCover(rnd, *block, 0.3 + 0.6 * std::exp(-d * d / (2 * sigma * sigma)), &layout, &built);
    }
  }
  const cv::Mat blocked = BlockedMask(layout, size);
  for (const auto& b : built) FillBlock(rnd, b.q, b.w, b.h, blocked, b.fill, &layout.buildings);
  return layout;
}

std::vector<cv::Point> Fixed(const Polyline& line) {
  std::vector<cv::Point> out;
  out.reserve(line.size());
  for (const auto& p : line) out.emplace_back(cvRound(p.x * (1 << kShift)), cvRound(p.y * (1 << kShift)));
  return out;
}

void Stroke(cv::Mat& img, const Polyline& line, const cv::Scalar& color, float width) {
  cv::polylines(img, std::vector<std::vector<cv::Point>>{Fixed(line)}, false, color,
                std::max(1, cvRound(width)), cv::LINE_AA, kShift);
}

void Fill(cv::Mat& img, const Polyline& outline, const cv::Scalar& color) {
  cv::fillPoly(img, std::vector<std::vector<cv::Point>>{Fixed(outline)}, color, cv::LINE_AA, kShift);
}

}  // namespace mapglue::synthetic
