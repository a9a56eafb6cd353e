// A synthetic scene's layout rendered as an aerial photo: textured ground, water and roads, trees,
// roofs with shadows, sensor noise.
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "mapglue/data/synthetic_layout.h"

namespace mapglue::synthetic {
namespace {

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

}  // namespace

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

}  // namespace mapglue::synthetic
