#include "mapglue/data/synthetic.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <random>
#include <vector>

#include "mapglue/core/error.h"

namespace mapglue {

void SceneOptions::Check() const {
  Require(size.width >= 64 && size.height >= 64 && size.width <= 8192 && size.height <= 8192,
          "scene size must be 64..8192 px per side, got ", size.width, "x", size.height);
}

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kShift = 3;  // sub-pixel bits for OpenCV drawing
using Polyline = std::vector<cv::Point2f>;

float F(double v) { return static_cast<float>(v); }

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

// ---- layout ------------------------------------------------------------------------------------

struct Road {
  Polyline points;
  float width = 8;
  bool major = false;
};

enum class Cover { kPark, kField, kForest };

struct Patch {
  Polyline outline;
  Cover cover = Cover::kPark;
  float stripe_angle = 0;  // fields only
  int tone = 0;            // index into the aerial palette of its cover
};

struct Building {
  std::array<cv::Point2f, 4> corners;
  int roof = 0;
  bool gable = false;
  float height = 3;  // shadow length in px
};

struct Layout {
  std::vector<Road> roads, rivers;
  std::vector<Polyline> lakes;
  std::vector<Patch> patches;
  std::vector<Building> buildings;
  uint64_t texture_seed = 0;
};

// A straight grid road: x = a + b * y for vertical lines, y = a + b * x for horizontal ones.
struct GridLine {
  double a = 0, b = 0;
  float width = 8;
  bool major = false;
};

using Quad = std::array<cv::Point2f, 4>;  // p00, p10, p11, p01

cv::Point2f Bilinear(const Quad& q, double u, double v) {
  return F((1 - u) * (1 - v)) * q[0] + F(u * (1 - v)) * q[1] + F(u * v) * q[2] + F((1 - u) * v) * q[3];
}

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

// ---- map rendering -----------------------------------------------------------------------------

cv::Mat RenderMap(const Layout& layout, cv::Size size) {
  cv::Mat img(size, CV_8UC3, cv::Scalar(242, 239, 233));
  for (const auto& p : layout.patches) {
    const cv::Scalar color = p.cover == Cover::kForest  ? cv::Scalar(173, 209, 158)
                             : p.cover == Cover::kField ? cv::Scalar(212, 232, 188)
                                                        : cv::Scalar(200, 230, 190);
    Fill(img, p.outline, color);
  }
  const cv::Scalar water(170, 211, 223);
  for (const auto& l : layout.lakes) Fill(img, l, water);
  for (const auto& r : layout.rivers) Stroke(img, r.points, water, r.width);
  // Casings first, then fills, minor roads below major ones.
  for (const auto& r : layout.roads) {
    Stroke(img, r.points, r.major ? cv::Scalar(214, 172, 120) : cv::Scalar(190, 186, 180), r.width + 2);
  }
  for (int major = 0; major < 2; ++major) {
    for (const auto& r : layout.roads) {
      if (r.major == (major == 1))
        Stroke(img, r.points, major ? cv::Scalar(252, 214, 164) : cv::Scalar(255, 255, 255), r.width);
    }
  }
  for (const auto& b : layout.buildings) {
    const Polyline outline(b.corners.begin(), b.corners.end());
    Fill(img, outline, cv::Scalar(217, 208, 201));
    cv::polylines(img, std::vector<std::vector<cv::Point>>{Fixed(outline)}, true, cv::Scalar(196, 184, 175),
                  1, cv::LINE_AA, kShift);
  }
  return img;
}

// ---- aerial rendering --------------------------------------------------------------------------

// Smooth noise with features of about `cell` px, roughly unit amplitude (CV_32F).
cv::Mat Noise(cv::Size size, cv::RNG& rng, double cell) {
  cv::Mat out;
  if (cell <= 1.5) {
    out.create(size, CV_32F);
    rng.fill(out, cv::RNG::NORMAL, 0, 1);
    return out;
  }
  cv::Mat small(static_cast<int>(size.height / cell) + 3, static_cast<int>(size.width / cell) + 3, CV_32F);
  rng.fill(small, cv::RNG::NORMAL, 0, 1.5);
  cv::resize(small, out, size, 0, 0, cv::INTER_CUBIC);
  return out;
}

// Sum of noise at several scales: {cell px, weight} pairs.
cv::Mat Fractal(cv::Size size, cv::RNG& rng, std::initializer_list<std::pair<double, double>> octaves) {
  cv::Mat sum(size, CV_32F, cv::Scalar(0));
  for (const auto& [cell, weight] : octaves) cv::scaleAdd(Noise(size, rng, cell), weight, sum, sum);
  return sum;
}

// base colour plus a brightness offset (CV_32F) -> CV_32FC3.
cv::Mat Tint(const cv::Vec3f& base, const cv::Mat& offset) {
  cv::Mat out(offset.size(), CV_32FC3);
  for (int y = 0; y < out.rows; ++y) {
    const float* o = offset.ptr<float>(y);
    cv::Vec3f* d = out.ptr<cv::Vec3f>(y);
    for (int x = 0; x < out.cols; ++x) d[x] = base + cv::Vec3f(o[x], o[x], o[x]);
  }
  return out;
}

// canvas = canvas * (1 - a) + texture * a, with a the 8-bit coverage.
void Blend(cv::Mat canvas, const cv::Mat& texture, const cv::Mat& alpha) {
  for (int y = 0; y < canvas.rows; ++y) {
    cv::Vec3f* c = canvas.ptr<cv::Vec3f>(y);
    const cv::Vec3f* t = texture.ptr<cv::Vec3f>(y);
    const uchar* a = alpha.ptr(y);
    for (int x = 0; x < canvas.cols; ++x) {
      if (a[x]) c[x] += (t[x] - c[x]) * (a[x] / 255.f);
    }
  }
}

// A premultiplied 8-bit layer: shapes drawn over black with matching coverage in `alpha`.
struct Layer {
  explicit Layer(cv::Size size)
      : color(size, CV_8UC3, cv::Scalar::all(0)), alpha(size, CV_8U, cv::Scalar(0)) {}
  void Circle(cv::Point2f c, float r, const cv::Scalar& col) {
    const cv::Point p(cvRound(c.x * (1 << kShift)), cvRound(c.y * (1 << kShift)));
    const int rr = cvRound(r * (1 << kShift));
    cv::circle(color, p, rr, col, cv::FILLED, cv::LINE_AA, kShift);
    cv::circle(alpha, p, rr, 255, cv::FILLED, cv::LINE_AA, kShift);
  }
  void Polygon(const Polyline& outline, const cv::Scalar& col) {
    Fill(color, outline, col), Fill(alpha, outline, 255);
  }
  // canvas = canvas * (1 - a) + color.
  void Composite(cv::Mat& canvas) const {
    for (int y = 0; y < canvas.rows; ++y) {
      cv::Vec3f* c = canvas.ptr<cv::Vec3f>(y);
      const cv::Vec3b* l = color.ptr<cv::Vec3b>(y);
      const uchar* a = alpha.ptr(y);
      for (int x = 0; x < canvas.cols; ++x) {
        if (a[x]) c[x] = c[x] * (1 - a[x] / 255.f) + cv::Vec3f(l[x][0], l[x][1], l[x][2]);
      }
    }
  }
  cv::Mat color, alpha;
};

cv::Scalar Jitter(cv::RNG& rng, cv::Vec3f base, float amount) {
  const float s = 1 + rng.uniform(-amount, amount);
  return cv::Scalar(base[0] * s, base[1] * s, base[2] * s);
}

// Tree crowns with a shadow to the lower right, scattered over `mask` at `density` trees per px.
void Trees(Layer& layer, const cv::Mat& mask, const cv::Rect& box, double density, cv::RNG& rng) {
  const int n = static_cast<int>(box.area() * density);
  for (int i = 0; i < n; ++i) {
    const cv::Point2f c{box.x + rng.uniform(0.f, F(box.width)), box.y + rng.uniform(0.f, F(box.height))};
    if (!mask.at<uchar>(static_cast<int>(c.y), static_cast<int>(c.x))) continue;
    const float r = rng.uniform(2.5f, 5.5f);
    layer.Circle(c + cv::Point2f(1.5f, 1.5f), r, cv::Scalar(18, 30, 16));
    layer.Circle(c, r, Jitter(rng, {52, 82, 42}, 0.25f));
    layer.Circle(c - cv::Point2f(r / 3, r / 3), r / 2, Jitter(rng, {78, 108, 58}, 0.2f));
  }
}

void PaintVegetation(cv::Mat& canvas, const Layout& layout, cv::RNG& rng) {
  static const cv::Vec3f kField[] = {{188, 170, 112}, {112, 140, 72}, {132, 106, 80}, {150, 166, 98}};
  static const cv::Vec3f kPark[] = {{104, 138, 70}, {118, 146, 78}, {96, 128, 66}};
  const cv::Rect frame({0, 0}, canvas.size());
  Layer trees(canvas.size());
  cv::Mat mask(canvas.size(), CV_8U);
  for (const auto& p : layout.patches) {
    const cv::Rect box = cv::boundingRect(p.outline) & frame;
    if (box.empty()) continue;
    mask(box).setTo(0);
    Fill(mask, p.outline, 255);
    cv::Mat tex;
    if (p.cover == Cover::kField) {
      cv::Mat noise = Fractal(box.size(), rng, {{24, 5}, {3, 3}});
      const float period = rng.uniform(3.f, 7.f), ca = std::cos(p.stripe_angle),
                  sa = std::sin(p.stripe_angle);
      for (int y = 0; y < box.height; ++y) {
        float* o = noise.ptr<float>(y);
        for (int x = 0; x < box.width; ++x) {
          o[x] += 9 * std::sin(2 * F(kPi) * ((x + box.x) * ca + (y + box.y) * sa) / period);
        }
      }
      tex = Tint(kField[p.tone % 4], noise);
    } else if (p.cover == Cover::kForest) {
      tex = Tint({38, 58, 32}, Fractal(box.size(), rng, {{12, 8}, {2, 5}}));
      Trees(trees, mask, box, 1.0 / 14, rng);
    } else {
      tex = Tint(kPark[p.tone % 3], Fractal(box.size(), rng, {{30, 6}, {4, 3}, {1, 2}}));
      Trees(trees, mask, box, 1.0 / 300, rng);
    }
    Blend(canvas(box), tex, mask(box));
  }
  trees.Composite(canvas);
}

// Dashes of `dash` px every `dash + gap` px along a polyline.
void DashedLine(cv::Mat& color, cv::Mat& alpha, const Polyline& line, float dash, float gap) {
  float t = 0;
  for (size_t i = 0; i + 1 < line.size(); ++i) {
    const cv::Point2f d = line[i + 1] - line[i];
    const float len = F(cv::norm(d));
    for (; t < len; t += dash + gap) {
      const Polyline seg{line[i] + d * (t / len), line[i] + d * (std::min(len, t + dash) / len)};
      Stroke(color, seg, cv::Scalar(205, 205, 195), 1);
      Stroke(alpha, seg, 255, 1);
    }
    t -= len;
  }
}

void PaintRoofs(cv::Mat& canvas, const Layout& layout, cv::RNG& rng) {
  static const cv::Vec3f kRoofs[] = {{150, 150, 150}, {122, 122, 128}, {182, 178, 170},
                                     {164, 78, 62},   {140, 62, 52},   {122, 92, 72},
                                     {146, 112, 88},  {204, 198, 188}, {96, 100, 106}};
  cv::Mat shadow(canvas.size(), CV_8U, cv::Scalar(0));
  for (const auto& b : layout.buildings) {
    std::vector<cv::Point2f> pts(b.corners.begin(), b.corners.end());
    for (const auto& c : b.corners) pts.push_back(c + cv::Point2f(b.height, b.height * 0.8f));
    std::vector<cv::Point2f> hull;
    cv::convexHull(pts, hull);
    Fill(shadow, hull, 255);
  }
  const cv::Mat dark = Tint({30, 32, 38}, Noise(canvas.size(), rng, 1) * 2);
  cv::Mat faded;
  cv::addWeighted(canvas, 0.45, dark, 0.55, 0, faded);
  Blend(canvas, faded, shadow);

  Layer roofs(canvas.size());
  for (const auto& b : layout.buildings) {
    const cv::Vec3f base = kRoofs[b.roof % 9] * (0.85f + 0.3f * ((b.roof >> 4) % 16) / 15.f);
    const auto& c = b.corners;
    if (b.gable) {
      const bool along = cv::norm(c[1] - c[0]) >= cv::norm(c[3] - c[0]);
      const Quad q = along ? Quad{c[0], c[1], c[2], c[3]} : Quad{c[1], c[2], c[3], c[0]};
      const cv::Point2f m0 = (q[0] + q[3]) / 2, m1 = (q[1] + q[2]) / 2;
      roofs.Polygon({q[0], q[1], m1, m0}, cv::Scalar(base * 1.08f));
      roofs.Polygon({m0, m1, q[2], q[3]}, cv::Scalar(base * 0.78f));
    } else {
      const cv::Point2f centre = (c[0] + c[1] + c[2] + c[3]) / 4;
      roofs.Polygon({c[0], c[1], c[2], c[3]}, cv::Scalar(base * 0.82f));
      Polyline inner;
      for (const auto& p : c) {
        const cv::Point2f d = centre - p;
        inner.push_back(p + d * F(std::min(0.4, 2.0 / std::max(1e-3, cv::norm(d)))));
      }
      roofs.Polygon(inner, cv::Scalar(base));
      if (cv::contourArea(inner) > 900) {  // a rooftop unit on big flat roofs
        const cv::Point2f u = centre + (inner[0] - centre) * rng.uniform(0.1f, 0.5f);
        roofs.Polygon({u, u + cv::Point2f(5, 0), u + cv::Point2f(5, 4), u + cv::Point2f(0, 4)},
                      cv::Scalar(base * 1.15f));
      }
    }
  }
  roofs.Composite(canvas);
}

cv::Mat RenderAerial(const Layout& layout, cv::Size size) {
  cv::RNG rng(layout.texture_seed);
  // Ground: grass and soil mixed at large scales, with detail at small ones.
  const cv::Mat mix = Fractal(size, rng, {{180, 0.5}, {70, 0.3}});
  const cv::Mat detail = Fractal(size, rng, {{20, 6}, {6, 4}, {1, 3}});
  cv::Mat canvas(size, CV_32FC3);
  const cv::Vec3f grass(108, 118, 74), soil(152, 136, 104);
  for (int y = 0; y < size.height; ++y) {
    const float* m = mix.ptr<float>(y);
    const float* d = detail.ptr<float>(y);
    cv::Vec3f* c = canvas.ptr<cv::Vec3f>(y);
    for (int x = 0; x < size.width; ++x) {
      const float t = std::clamp(0.5f + m[x], 0.f, 1.f);
      c[x] = grass + (soil - grass) * t + cv::Vec3f(d[x], d[x], d[x]);
    }
  }
  PaintVegetation(canvas, layout, rng);

  cv::Mat mask(size, CV_8U, cv::Scalar(0));
  for (const auto& l : layout.lakes) Fill(mask, l, 255);
  for (const auto& r : layout.rivers) Stroke(mask, r.points, 255, r.width);
  Blend(canvas, Tint({34, 60, 66}, Fractal(size, rng, {{120, 8}, {25, 3}, {2, 1}})), mask);

  mask.setTo(0);
  for (const auto& r : layout.roads) Stroke(mask, r.points, 255, r.width + 2);
  Blend(canvas, Tint({84, 85, 88}, Fractal(size, rng, {{40, 5}, {8, 3}, {1, 4}})), mask);
  Layer marks(size);
  for (const auto& r : layout.roads) {
    if (r.major && rng.uniform(0.f, 1.f) < 0.7f) DashedLine(marks.color, marks.alpha, r.points, 6, 9);
  }
  marks.Composite(canvas);

  // Garden and roadside trees where the layout leaves free ground (the map does not show them).
  mask.setTo(0);
  for (const auto& r : layout.roads) Stroke(mask, r.points, 255, r.width + 8);
  for (const auto& b : layout.buildings) {
    const Polyline outline{b.corners[0], b.corners[1], b.corners[2], b.corners[3], b.corners[0]};
    Fill(mask, outline, 255), Stroke(mask, outline, 255, 9);
  }
  for (const auto& p : layout.patches) Fill(mask, p.outline, 255);
  for (const auto& l : layout.lakes) Fill(mask, l, 255);
  for (const auto& r : layout.rivers) Stroke(mask, r.points, 255, r.width + 4);
  cv::bitwise_not(mask, mask);
  Layer trees(size);
  Trees(trees, mask, cv::Rect({0, 0}, size), 1.0 / 700, rng);
  trees.Composite(canvas);

  PaintRoofs(canvas, layout, rng);
  cv::GaussianBlur(canvas, canvas, cv::Size(0, 0), 0.7);
  cv::Mat sensor(size, CV_32FC3);
  rng.fill(sensor, cv::RNG::NORMAL, 0, 2.5);
  canvas += sensor;
  cv::Mat out;
  canvas.convertTo(out, CV_8UC3);
  return out;
}

}  // namespace

SyntheticScene GenerateScene(const SceneOptions& options) {
  options.Check();
  const Layout layout = MakeLayout(options.size, options.seed);
  return {RenderMap(layout, options.size), RenderAerial(layout, options.size)};
}

}  // namespace mapglue
