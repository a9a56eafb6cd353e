#include "mapglue/train/modality.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "mapglue/core/error.h"

namespace mapglue {

const char* ModalityName(Modality kind) {
  switch (kind) {
    case Modality::kCurve: return "curve";
    case Modality::kChannelMix: return "channel_mix";
    case Modality::kSpeckle: return "speckle";
    case Modality::kMap: return "map";
    case Modality::kEdges: return "edges";
    case Modality::kBlurred: return "blurred";
    case Modality::kWebMap: return "web_map";
  }
  return "unknown";
}

namespace {

double Uniform(std::mt19937_64& rng, double a, double b) {
  return std::uniform_real_distribution<double>(a, b)(rng);
}
int UniformInt(std::mt19937_64& rng, int a, int b) {
  return std::uniform_int_distribution<int>(a, b)(rng);
}
bool Chance(std::mt19937_64& rng, double p) {
  return Uniform(rng, 0, 1) < p;
}

// The input as three 8-bit channels (a gray input replicated), so every rendering has one path.
cv::Mat ThreeChannels(const cv::Mat& image) {
  if (image.type() == CV_8UC3) return image;
  cv::Mat rgb;
  cv::cvtColor(image, rgb, cv::COLOR_GRAY2RGB);
  return rgb;
}

// Gray with Image::Gray's weights (RGB order), CV_8UC1.
cv::Mat Gray8(const cv::Mat& rgb) {
  cv::Mat gray;
  cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
  return gray;
}

cv::Mat Gray01(const cv::Mat& rgb) {
  cv::Mat f;
  Gray8(rgb).convertTo(f, CV_32F, 1.0 / 255);
  return f;
}

// The renderings work in place where OpenCV allows it: a fresh 1 MB buffer per step costs more in
// page faults than the arithmetic on it (the speckle at 512 px took 25 ms with a new buffer per
// step, 4-8 ms in place, on the 2-core VM it was written on).
void Clip01(cv::Mat& f) {
  cv::max(f, 0.0, f);
  cv::min(f, 1.0, f);
}

// A 1 x 256 CV_32F lookup table over 8-bit intensities: knots at the ends and at 3-6 jittered inner
// positions, each segment going up or down by a random step, at least one turn among them (so the
// curve is never monotonic: some intensity order is inverted), smoothstep between knots (C1, no
// overshoot, stays in [0, 1]).
cv::Mat RandomCurve(std::mt19937_64& rng) {
  const int inner = UniformInt(rng, 3, 6);
  std::vector<double> x{0}, dir;
  for (int i = 0; i < inner; ++i) x.push_back((i + Uniform(rng, 0.2, 0.8)) / inner);
  x.push_back(1);
  const size_t segments = x.size() - 1;
  for (size_t i = 0; i < segments; ++i) dir.push_back(Chance(rng, 0.5) ? 1 : -1);
  if (std::all_of(dir.begin(), dir.end(), [&](double d) { return d == dir[0]; }))
    dir[UniformInt(rng, 0, static_cast<int>(segments) - 1)] *= -1;
  std::vector<double> y{Uniform(rng, 0, 1)};
  for (size_t i = 0; i < segments; ++i) {
    double next = y.back() + dir[i] * Uniform(rng, 0.2, 0.7);
    // A step leaving [0, 1] is folded back: still a change of direction, never a flat clamp.
    if (next > 1) next = 2 - next;
    if (next < 0) next = -next;
    y.push_back(std::clamp(next, 0.0, 1.0));
  }
  cv::Mat lut(1, 256, CV_32F);
  size_t seg = 0;
  for (int v = 0; v < 256; ++v) {
    const double t = v / 255.0;
    while (seg + 1 < segments && t > x[seg + 1]) ++seg;
    const double u = std::clamp((t - x[seg]) / (x[seg + 1] - x[seg]), 0.0, 1.0);
    const double s = u * u * (3 - 2 * u);
    lut.at<float>(v) = static_cast<float>(y[seg] + (y[seg + 1] - y[seg]) * s);
  }
  return lut;
}

cv::Mat Curve(const cv::Mat& rgb, std::mt19937_64& rng) {
  cv::Mat out;
  cv::LUT(Gray8(rgb), RandomCurve(rng), out);
  return out;
}

// Thermal/NIR-like: another weighting of the bands than luminance's, negative weights included, so
// regions of equal brightness separate and bright ones may turn dark; stretched over its own range.
cv::Mat ChannelMix(const cv::Mat& rgb, std::mt19937_64& rng) {
  float w[3];
  for (float& c : w) c = static_cast<float>(Uniform(rng, -1, 1) / 255);
  cv::Mat out(rgb.size(), CV_32F);
  for (int r = 0; r < rgb.rows; ++r) {
    const cv::Vec3b* in = rgb.ptr<cv::Vec3b>(r);
    float* o = out.ptr<float>(r);
    for (int c = 0; c < rgb.cols; ++c) o[c] = w[0] * in[c][0] + w[1] * in[c][1] + w[2] * in[c][2];
  }
  double lo, hi;
  cv::minMaxLoc(out, &lo, &hi);
  if (hi - lo < 1e-6) return cv::Mat(rgb.size(), CV_32F, cv::Scalar(0.5));
  if (Chance(rng, 0.5)) std::swap(lo, hi);  // inverted
  out.convertTo(out, CV_32F, 1 / (hi - lo), -lo / (hi - lo));
  Clip01(out);  // rounding may leave the extremes a few ulp outside [0, 1]
  return out;
}

// SAR-like. Intensity speckle of L looks is the reflectivity times Gamma(L, 1 / L) noise (mean 1);
// for whole L that is the mean of L unit exponentials, -ln(U_1 ... U_L) / L, which costs L uniform
// fills and one log instead of a per-pixel gamma sampler. The noise is correlated over about a
// pixel, as in SAR products sampled finer than their resolution. Shown as amplitude (sqrt) or in a
// log (dB-like) scale, as SAR products are.
cv::Mat Speckle(const cv::Mat& rgb, std::mt19937_64& rng) {
  cv::Mat reflect = Gray01(rgb);
  if (Chance(rng, 0.3)) cv::LUT(Gray8(rgb), RandomCurve(rng), reflect);
  cv::GaussianBlur(reflect, reflect, cv::Size(0, 0), Uniform(rng, 0.7, 1.5));
  reflect.convertTo(reflect, CV_32F, 0.97, 0.03);  // no pixel exactly dark: the noise stays visible everywhere
  const int looks = UniformInt(rng, 1, 4);
  cv::RNG cv_rng(rng());
  cv::Mat noise(rgb.size(), CV_32F), u(rgb.size(), CV_32F);
  cv_rng.fill(noise, cv::RNG::UNIFORM, 1e-6, 1.0);
  for (int l = 1; l < looks; ++l) {
    cv_rng.fill(u, cv::RNG::UNIFORM, 1e-6, 1.0);
    cv::multiply(noise, u, noise);
  }
  cv::log(noise, noise);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), Uniform(rng, 0.4, 0.8));
  cv::multiply(reflect, noise, reflect, -1.0 / looks);  // the intensity
  if (Chance(rng, 0.5)) {
    cv::sqrt(reflect, reflect);
    reflect.convertTo(reflect, CV_32F, 1 / (2 * std::max(1e-6, cv::mean(reflect)[0])));
  } else {
    const double eps = 0.01, top = 4 * std::max(1e-6, cv::mean(reflect)[0]);
    reflect += eps;
    cv::log(reflect, reflect);
    const double scale = 1 / (std::log(top + eps) - std::log(eps));
    reflect.convertTo(reflect, CV_32F, scale, -std::log(eps) * scale);
  }
  Clip01(reflect);
  return reflect;
}

// Map-like. Colour clusters come from a small k-means on sampled pixels, but every pixel is
// labelled at full resolution (through a table over 15-bit colours), so segment boundaries stay
// exactly where the image's colour changes: clustering a downscaled image would move them by up
// to the scale factor. Each cluster gets its own flat gray; boundaries (both sides, so the line is
// centred on them) are drawn dark. Median filters of 3 px only: larger ones round the corners off.
cv::Mat MapLike(const cv::Mat& rgb, std::mt19937_64& rng) {
  cv::Mat smooth;
  cv::medianBlur(rgb, smooth, 3);
  const int k = UniformInt(rng, 3, 6), samples = 2048;
  std::vector<cv::Vec3f> pts(samples);
  std::uniform_int_distribution<int> px(0, smooth.cols - 1), py(0, smooth.rows - 1);
  for (auto& p : pts) {
    const int y = py(rng), x = px(rng);  // two statements: argument order would be unspecified
    p = smooth.at<cv::Vec3b>(y, x);
  }
  std::vector<cv::Vec3f> centres;
  const auto nearest = [&](const cv::Vec3f& p, float* dist2 = nullptr) {
    int best = 0;
    float dist = std::numeric_limits<float>::max();
    for (size_t c = 0; c < centres.size(); ++c) {
      const cv::Vec3f d = p - centres[c];
      const float d2 = d.dot(d);
      if (d2 < dist) dist = d2, best = static_cast<int>(c);
    }
    if (dist2) *dist2 = dist;
    return best;
  };
  // k-means++ seeding: each centre drawn with probability proportional to the squared distance to
  // the nearest one so far. Uniform seeding puts most centres in the colour that covers most of the
  // image, and the small, distinct objects (buildings, roads) then merge into it.
  centres.push_back(pts[std::uniform_int_distribution<int>(0, samples - 1)(rng)]);
  std::vector<double> d2(samples);
  while (static_cast<int>(centres.size()) < k) {
    for (int i = 0; i < samples; ++i) {
      float d;
      nearest(pts[i], &d);
      d2[i] = d;
    }
    if (std::all_of(d2.begin(), d2.end(), [](double v) { return v == 0; })) break;  // fewer colours than k
    centres.push_back(pts[std::discrete_distribution<int>(d2.begin(), d2.end())(rng)]);
  }
  // Our own few Lloyd iterations: cv::kmeans draws from OpenCV's global RNG, which would make the
  // sample depend on the thread that renders it.
  for (int iter = 0; iter < 8; ++iter) {
    std::vector<cv::Vec3d> sum(centres.size(), cv::Vec3d(0, 0, 0));
    std::vector<int> count(centres.size(), 0);
    for (const auto& p : pts) {
      const int c = nearest(p);
      sum[c] += cv::Vec3d(p), ++count[c];
    }
    for (size_t c = 0; c < centres.size(); ++c)
      if (count[c] > 0) centres[c] = cv::Vec3f(sum[c] * (1.0 / count[c]));  // an empty cluster stays put
  }
  // Distinct grays (a shuffled ladder, jittered within its rungs), so neighbouring clusters stay apart.
  const int clusters = static_cast<int>(centres.size());
  std::vector<int> rung(clusters);
  std::iota(rung.begin(), rung.end(), 0);
  std::shuffle(rung.begin(), rung.end(), rng);
  std::vector<uint8_t> level(clusters);
  for (int c = 0; c < clusters; ++c)
    level[c] = cv::saturate_cast<uint8_t>(255 * (0.25 + 0.75 * (rung[c] + Uniform(rng, 0.15, 0.85)) / clusters));
  std::vector<uint8_t> table(1 << 15);
  for (int i = 0; i < (1 << 15); ++i)
    table[i] = level[nearest(cv::Vec3f(((i >> 10) & 31) * 8 + 4.f, ((i >> 5) & 31) * 8 + 4.f, (i & 31) * 8 + 4.f))];
  cv::Mat flat(smooth.size(), CV_8U);
  for (int r = 0; r < smooth.rows; ++r) {
    const cv::Vec3b* s = smooth.ptr<cv::Vec3b>(r);
    uint8_t* l = flat.ptr<uint8_t>(r);
    for (int c = 0; c < smooth.cols; ++c) l[c] = table[(s[c][0] >> 3) << 10 | (s[c][1] >> 3) << 5 | (s[c][2] >> 3)];
  }
  cv::medianBlur(flat, flat, 3);  // specks of a pixel are not map segments
  cv::Mat out;
  flat.convertTo(out, CV_32F, 1.0 / 255);
  if (Chance(rng, 0.75)) {
    cv::morphologyEx(flat, flat, cv::MORPH_GRADIENT, cv::Mat::ones(3, 3, CV_8U));
    out.setTo(Uniform(rng, 0, 0.15), flat > 0);
  }
  return out;
}

// Edge-only: gradient magnitude of the smoothed gray, or Canny edges (optionally dilated, softened);
// either bright on black or dark on white.
cv::Mat EdgesOnly(const cv::Mat& rgb, std::mt19937_64& rng) {
  cv::Mat gray = Gray01(rgb), out;
  cv::GaussianBlur(gray, gray, cv::Size(0, 0), Uniform(rng, 1, 2));
  if (Chance(rng, 0.5)) {
    cv::Mat gy;
    cv::Sobel(gray, out, CV_32F, 1, 0);
    cv::Sobel(gray, gy, CV_32F, 0, 1);
    cv::magnitude(out, gy, out);
    const double mean = std::max(1e-6, cv::mean(out)[0]);
    out.convertTo(out, CV_32F, 1 / (Uniform(rng, 2, 5) * mean));
    cv::min(out, 1.0, out);
    cv::pow(out, Uniform(rng, 0.5, 1), out);
  } else {
    cv::Mat gray8;
    gray.convertTo(gray8, CV_8U, 255);
    // The high threshold is a quantile of the gradient (L1, as Canny's) over sampled pixels: the
    // strongest 5-20 % start edges, whether the image is a busy city or a field. A multiple of the
    // mean gradient left busy images with almost no edge.
    cv::Mat gx, gy;
    cv::Sobel(gray8, gx, CV_16S, 1, 0);
    cv::Sobel(gray8, gy, CV_16S, 0, 1);
    std::vector<int> grad(1024);
    std::uniform_int_distribution<int> px(0, gray8.cols - 1), py(0, gray8.rows - 1);
    for (int& g : grad) {
      const int y = py(rng), x = px(rng);
      g = std::abs(gx.at<int16_t>(y, x)) + std::abs(gy.at<int16_t>(y, x));
    }
    const auto nth = grad.begin() + static_cast<long>(grad.size() * (1 - Uniform(rng, 0.05, 0.2)));
    std::nth_element(grad.begin(), nth, grad.end());
    const double high = std::max(4, *nth);
    cv::Canny(gx, gy, gray8, 0.4 * high, high);
    if (Chance(rng, 0.5)) cv::dilate(gray8, gray8, cv::Mat::ones(3, 3, CV_8U));  // odd kernel: no shift
    gray8.convertTo(out, CV_32F, 1.5 / 255);
    cv::GaussianBlur(out, out, cv::Size(0, 0), Uniform(rng, 0.5, 1));
    cv::min(out, 1.0, out);
  }
  if (Chance(rng, 0.5)) out.convertTo(out, CV_32F, -1, 1);  // dark edges on white
  return out;
}

// Web-map style, as online maps draw the ground (MapGlue's electronic maps): every pixel gets a
// land-cover class from its colour (water: blue over red or very dark; vegetation: green excess;
// buildings: bright and unsaturated, or red roofs; bare ground: the rest), cleaned to flat areas,
// and each class a pale fill, close in gray as map palettes are. Thin structures brighter (or,
// drawn at random, darker) than their surroundings become roads: a light line with a dark casing.
// Buildings get a thin outline. Labels (random letters with a white halo) and pins are drawn over
// it as clutter that the other view does not have. The classes and roads follow the input's
// boundaries pixel for pixel; only the clutter is placed at random.
cv::Mat WebMap(const cv::Mat& rgb, std::mt19937_64& rng) {
  enum : uint8_t { kGround = 0, kWater = 1, kVegetation = 2, kBuilding = 3 };
  cv::Mat smooth;
  cv::medianBlur(rgb, smooth, 5);
  // Per pixel: the land-cover class, and whether it looks like asphalt (unsaturated, mid-dark),
  // the wider streets' candidates below.
  cv::Mat cls(rgb.size(), CV_8U), asphalt(rgb.size(), CV_8U);
  for (int r = 0; r < smooth.rows; ++r) {
    const cv::Vec3b* p = smooth.ptr<cv::Vec3b>(r);
    uint8_t* c = cls.ptr<uint8_t>(r);
    uint8_t* a = asphalt.ptr<uint8_t>(r);
    for (int x = 0; x < smooth.cols; ++x) {
      const int hi8 = std::max({p[x][0], p[x][1], p[x][2]}), lo8 = std::min({p[x][0], p[x][1], p[x][2]});
      a[x] = hi8 > 45 && hi8 < 150 && hi8 - lo8 < 0.18 * hi8 ? 255 : 0;
      const float R = p[x][0] / 255.f, G = p[x][1] / 255.f, B = p[x][2] / 255.f;
      const float hi = std::max({R, G, B}), lo = std::min({R, G, B});
      const float saturation = hi > 0 ? (hi - lo) / hi : 0;
      if ((B > R + 0.06f && B >= G - 0.02f) || hi < 0.16f) c[x] = kWater;
      else if (2 * G - R - B > 0.08f && G > R) c[x] = kVegetation;
      else if ((hi > 0.62f && saturation < 0.25f) || (R > G + 0.12f && R > B + 0.12f)) c[x] = kBuilding;
      else c[x] = kGround;
    }
  }
  cv::medianBlur(cls, cls, 5);
  // Pale fills: ground the lightest, water the darkest, each jittered (map providers differ).
  const double base[4] = {0.93, 0.76, 0.84, 0.80};
  float fill[4];
  for (int k = 0; k < 4; ++k) fill[k] = static_cast<float>(std::clamp(base[k] + Uniform(rng, -0.06, 0.06), 0.0, 1.0));
  cv::Mat out(rgb.size(), CV_32F);
  for (int r = 0; r < cls.rows; ++r) {
    const uint8_t* c = cls.ptr<uint8_t>(r);
    float* o = out.ptr<float>(r);
    for (int x = 0; x < cls.cols; ++x) o[x] = fill[c[x]];
  }
  const cv::Mat cross = cv::getStructuringElement(cv::MORPH_CROSS, cv::Size(3, 3));
  if (Chance(rng, 0.7)) {  // building outlines, on the inner side of the boundary
    cv::Mat inner, buildings = cls == kBuilding;
    cv::erode(buildings, inner, cross);
    out.setTo(std::max(0.0f, fill[kBuilding] - static_cast<float>(Uniform(rng, 0.12, 0.25))), buildings & ~inner);
  }
  // Roads: the strongest thin structures of the gray image (a top-hat at the width of a street).
  cv::Mat gray = Gray8(smooth), thin;
  const int width = 2 * UniformInt(rng, 3, 5) + 1;
  const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(width, width));
  cv::morphologyEx(gray, thin, Chance(rng, 0.7) ? cv::MORPH_TOPHAT : cv::MORPH_BLACKHAT, kernel);
  std::vector<int> sample(1024);
  std::uniform_int_distribution<int> px(0, thin.cols - 1), py(0, thin.rows - 1);
  for (int& v : sample) {
    const int y = py(rng), x = px(rng);
    v = thin.at<uint8_t>(y, x);
  }
  const auto nth = sample.begin() + static_cast<long>(sample.size() * (1 - Uniform(rng, 0.04, 0.10)));
  std::nth_element(sample.begin(), nth, sample.end());
  cv::Mat roads = thin > std::max(24, *nth), casing;
  // Wider streets: the asphalt pixels, as a road when the piece is long.
  cv::morphologyEx(asphalt, asphalt, cv::MORPH_OPEN, kernel);  // narrower than a street: not one
  roads |= asphalt;
  cv::morphologyEx(roads, roads, cv::MORPH_OPEN, cross);  // specks are not roads
  // Only long, thin pieces are roads: at least 24 px along their longer side, filling under half
  // of their bounding box (a line, a bend, a junction, a street grid), not blobs (a roof, a car).
  cv::Mat piece_of, stats, centroids;
  const int pieces = cv::connectedComponentsWithStats(roads, piece_of, stats, centroids, 8, CV_32S);
  std::vector<uint8_t> keep(pieces, 0);
  for (int i = 1; i < pieces; ++i) {
    const int w = stats.at<int>(i, cv::CC_STAT_WIDTH), h = stats.at<int>(i, cv::CC_STAT_HEIGHT);
    keep[i] = std::max(w, h) >= 24 && stats.at<int>(i, cv::CC_STAT_AREA) < 0.5 * w * h;
  }
  for (int r = 0; r < roads.rows; ++r) {
    const int* l = piece_of.ptr<int>(r);
    uint8_t* m = roads.ptr<uint8_t>(r);
    for (int x = 0; x < roads.cols; ++x) m[x] = keep[l[x]] ? 255 : 0;
  }
  cv::dilate(roads, casing, cross);
  out.setTo(static_cast<float>(Uniform(rng, 0.45, 0.65)), casing);
  out.setTo(static_cast<float>(Uniform(rng, 0.95, 1.0)), roads);
  // Clutter: labels with a halo, and pins.
  const int labels = UniformInt(rng, 0, 3 + out.rows * out.cols / 40000);
  for (int i = 0; i < labels; ++i) {
    std::string text(UniformInt(rng, 3, 10), 'a');
    for (char& ch : text) ch = static_cast<char>((Chance(rng, 0.2) ? 'A' : 'a') + UniformInt(rng, 0, 25));
    const double scale = Uniform(rng, 0.3, 0.6);
    const cv::Point at(UniformInt(rng, 0, out.cols - 1), UniformInt(rng, 0, out.rows - 1));
    const double ink = Uniform(rng, 0.15, 0.4);
    cv::putText(out, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(1.0), 3, cv::LINE_AA);
    cv::putText(out, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(ink), 1, cv::LINE_AA);
  }
  const int pins = UniformInt(rng, 0, 2);
  for (int i = 0; i < pins; ++i) {
    const int radius = UniformInt(rng, 4, 8);
    const cv::Point c(UniformInt(rng, 0, out.cols - 1), UniformInt(rng, 0, out.rows - 1));
    const double ink = Uniform(rng, 0.2, 0.5);
    const std::vector<cv::Point> tip{{c.x - radius, c.y}, {c.x + radius, c.y}, {c.x, c.y + 2 * radius}};
    cv::fillConvexPoly(out, tip, cv::Scalar(ink), cv::LINE_AA);
    cv::circle(out, c, radius, cv::Scalar(ink), cv::FILLED, cv::LINE_AA);
    cv::circle(out, c, std::max(1, radius / 3), cv::Scalar(1.0), cv::FILLED, cv::LINE_AA);
  }
  Clip01(out);
  return out;
}

}  // namespace

cv::Mat SimulateModality(const cv::Mat& image, Modality kind, std::mt19937_64& rng) {
  Require(!image.empty() && (image.type() == CV_8UC3 || image.type() == CV_8UC1),
          "modality simulation: expected a non-empty CV_8UC3 or CV_8UC1 image");
  const cv::Mat rgb = ThreeChannels(image);
  switch (kind) {
    case Modality::kCurve: return Curve(rgb, rng);
    case Modality::kChannelMix: return ChannelMix(rgb, rng);
    case Modality::kSpeckle: return Speckle(rgb, rng);
    case Modality::kMap: return MapLike(rgb, rng);
    case Modality::kEdges: return EdgesOnly(rgb, rng);
    case Modality::kWebMap: return WebMap(rgb, rng);
    case Modality::kBlurred: {
      const auto inner = static_cast<Modality>(UniformInt(rng, 0, static_cast<int>(Modality::kBlurred) - 1));
      cv::Mat out = SimulateModality(rgb, inner, rng);
      cv::GaussianBlur(out, out, cv::Size(0, 0), Uniform(rng, 2, 4));  // symmetric: no shift
      return out;
    }
  }
  Fail("modality simulation: unknown kind ", static_cast<int>(kind));
}

cv::Mat SimulateModality(const cv::Mat& image, std::mt19937_64& rng) {
  return SimulateModality(image, static_cast<Modality>(UniformInt(rng, 0, kModalityCount - 1)), rng);
}

}  // namespace mapglue
