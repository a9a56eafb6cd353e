// Draws a learning curve: validation numbers against pair samples seen, one line per series.
//   bench_curve CURVE.csv OUT.png [TITLE]
// CURVE.csv has the header `samples,series,value` and a row per measurement (series: any label,
// e.g. "Optical-Map easy AUC@5"). The PNG is written to a temporary file and renamed.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <string>
#include <vector>

namespace {

struct Point {
  double samples, value;
};

std::map<std::string, std::vector<Point>> ReadCurve(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open");
  std::string line;
  if (!std::getline(in, line) || line.rfind("samples,series,value", 0) != 0)
    throw std::runtime_error(path + ": the first line must be 'samples,series,value'");
  std::map<std::string, std::vector<Point>> series;
  for (int number = 2; std::getline(in, line); ++number) {
    if (line.empty()) continue;
    const size_t a = line.find(','), b = line.rfind(',');
    if (a == std::string::npos || a == b)
      throw std::runtime_error(path + ":" + std::to_string(number) + ": need samples,series,value");
    try {
      size_t used = 0;
      const std::string s = line.substr(0, a), v = line.substr(b + 1);
      const double samples = std::stod(s, &used);
      if (used != s.size()) throw std::invalid_argument(s);
      const double value = std::stod(v, &used);
      if (used != v.size() || !std::isfinite(value) || !std::isfinite(samples)) throw std::invalid_argument(v);
      series[line.substr(a + 1, b - a - 1)].push_back({samples, value});
    } catch (const std::logic_error&) {
      throw std::runtime_error(path + ":" + std::to_string(number) + ": samples and value must be numbers");
    }
  }
  if (series.empty()) throw std::runtime_error(path + ": no rows");
  for (auto& [name, points] : series)
    std::sort(points.begin(), points.end(), [](const Point& p, const Point& q) { return p.samples < q.samples; });
  return series;
}

// A step of 1, 2 or 5 times a power of ten that splits `range` into about `ticks` parts.
double NiceStep(double range, int ticks) {
  const double raw = range / ticks, power = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0})
    if (m * power >= raw) return m * power;
  return 10 * power;
}

std::string Number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

void Plot(const std::map<std::string, std::vector<Point>>& series, const std::string& title, const std::string& out) {
  const int font = cv::FONT_HERSHEY_SIMPLEX;
  // The legend is as wide as its longest label, so that no label is cut off.
  int label = 0, baseline = 0;
  for (const auto& [name, points] : series) label = std::max(label, cv::getTextSize(name, font, 0.45, 1, &baseline).width);
  const int row_height = 24, rows = static_cast<int>(series.size());
  const int plot = 580, left = 80, right = 80 + label, top = 50, bottom = 60, width = left + plot + right,
            height = std::max(600, top + 40 + row_height * rows);
  double x0 = 1e300, x1 = -1e300, y1 = 0;
  for (const auto& [name, points] : series)
    for (const Point& p : points) x0 = std::min(x0, p.samples), x1 = std::max(x1, p.samples), y1 = std::max(y1, p.value);
  if (x1 <= x0) x1 = x0 + 1;
  const double ystep = NiceStep(std::max(y1, 1.0), 5), xstep = NiceStep(x1 - x0, 6);
  y1 = std::ceil(std::max(y1, 1.0) / ystep) * ystep;
  x0 = std::floor(x0 / xstep) * xstep, x1 = std::ceil(x1 / xstep) * xstep;
  const auto px = [&](double x) { return left + static_cast<int>((x - x0) / (x1 - x0) * (width - left - right)); };
  const auto py = [&](double y) { return height - bottom - static_cast<int>(y / y1 * (height - top - bottom)); };

  cv::Mat canvas(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Scalar ink(40, 40, 40), grid(225, 225, 225);
  for (double y = 0; y <= y1 + 1e-9; y += ystep) {
    cv::line(canvas, {px(x0), py(y)}, {px(x1), py(y)}, grid, 1);
    cv::putText(canvas, Number(y), {left - 45, py(y) + 5}, font, 0.45, ink, 1, cv::LINE_AA);
  }
  for (double x = x0; x <= x1 + 1e-9; x += xstep) {
    cv::line(canvas, {px(x), py(0)}, {px(x), py(0) + 5}, ink, 1);
    cv::putText(canvas, Number(x), {px(x) - 20, py(0) + 22}, font, 0.45, ink, 1, cv::LINE_AA);
  }
  cv::rectangle(canvas, {px(x0), py(y1)}, {px(x1), py(0)}, ink, 1);
  cv::putText(canvas, "pair samples seen", {left + 200, height - 15}, font, 0.55, ink, 1, cv::LINE_AA);
  cv::putText(canvas, title, {left, 30}, font, 0.65, ink, 1, cv::LINE_AA);

  // One hue per series, spread by the golden ratio so that neighbours in the legend differ.
  const auto colour_of = [](int row) {
    cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar(std::fmod(row * 0.618034, 1.0) * 180, 220, row % 2 ? 150 : 200)), bgr;
    cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
    const cv::Vec3b c = bgr.at<cv::Vec3b>(0, 0);
    return cv::Scalar(c[0], c[1], c[2]);
  };
  int row = 0;
  for (const auto& [name, points] : series) {
    const cv::Scalar colour = colour_of(row);
    for (size_t i = 0; i < points.size(); ++i) {
      const cv::Point p(px(points[i].samples), py(points[i].value));
      cv::circle(canvas, p, 4, colour, cv::FILLED, cv::LINE_AA);
      if (i > 0) cv::line(canvas, {px(points[i - 1].samples), py(points[i - 1].value)}, p, colour, 2, cv::LINE_AA);
    }
    const int ly = top + 20 + row_height * row++;
    cv::line(canvas, {width - right + 20, ly - 4}, {width - right + 50, ly - 4}, colour, 2, cv::LINE_AA);
    cv::putText(canvas, name, {width - right + 58, ly}, font, 0.45, ink, 1, cv::LINE_AA);
  }
  const std::string tmp = out + ".tmp.png";
  if (!cv::imwrite(tmp, canvas)) throw std::runtime_error(out + ": cannot write");
  std::filesystem::rename(tmp, out);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3 || argc > 4) {
    std::cerr << "usage: bench_curve CURVE.csv OUT.png [TITLE]\n";
    return 1;
  }
  try {
    Plot(ReadCurve(argv[1]), argc == 4 ? argv[3] : "validation AUC@5 (%)", argv[2]);
  } catch (const std::exception& e) {
    std::cerr << "bench_curve: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
