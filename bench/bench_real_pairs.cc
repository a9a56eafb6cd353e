// A gallery of real pairs (not run by ctest): registers every pair of the folders given with the
// library's default registration, as `mapglue match` runs it (one ImageMatcher with default
// MatchOptions, reused for all pairs), and writes what a visitor needs to judge it at a glance.
//
//   bench_real_pairs DIR... [--reference FILE] [--out DIR] [--repeats N] [--set NAME=VALUE]...
//                                                              (bench/real_pairs.sh runs it)
//
// --set changes one of match's defaults for the default's run (SIFT's baseline keeps its own):
// method (fastmapglue, sift, fastmapglue+sift, ...), max_side, max_keypoints, rotations,
// stop_nfa, orientation_scale, orientation_keypoints, rematch, refine (0/1), refine_points (0/1);
// the table's setup line names what was changed. --repeats N (default 2): each pair's default runs
// N times and keeps its fastest time; so does SIFT's baseline, timed on every pair after them.
//
// A pair is L{k}.* (image0) with R{k}.* (image1) in one folder; it is named FOLDER-L{k}
// (map-visible-L1). Per pair: success or the failure reason, the winning method, inliers and the
// wall time of the Match call. With --reference (a JSON file {"pairs": {"map-visible-L1":
// {"image0": "map-visible/L1.jpg", "image1": ..., "H_1_from_0": 3x3}}}, paths relative to its
// folder) also the mean corner distance of the estimate to the reference in image0's pixels
// (MeanCornerError), and the verdict: "right" under 8 px; a success at 8 px or more is a false
// success. The references were found by mapglue's registration and checked by eye on an overlay:
// good to a few pixels, not ground truth. 8 px tells a right registration from a wrong one; a
// smaller tolerance would measure the references' own error.
//
// Writes into --out (default real-pairs-out), each file atomically, table.md last:
//   table.md     a Markdown table (pair, result, method, inliers, seconds, px to reference,
//                verdict) and a line of totals;
//   table.csv    the same per pair, for scripts;
//   gallery.png  a contact sheet, one tile per pair: the checkerboard overlay of the registered
//                pair (CheckerboardOverlay, as match's overlay.png) or, on failure, the two
//                images side by side and dimmed, with a caption strip under each tile.
// Bad input (a missing folder, a folder without pairs, an L without its R, an unreadable
// reference) is an error naming the file, exit status 1. A pair whose images cannot be read is
// recorded as a failure, the outputs are written, and the exit status is 1.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "bench_main.h"
#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/json_util.h"
#include "mapglue/core/timer.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/io/image.h"
#include "mapglue/mapglue.h"
#include "mapglue/viz/draw.h"

namespace mapglue {
namespace {

namespace fs = std::filesystem;

// Mean corner distance to the reference below which a registration counts as right, px of image0.
constexpr double kTolerancePx = 8.0;

struct Pair {
  std::string name;          // FOLDER-L{k}
  std::string path0, path1;  // L{k}.*, R{k}.*
};

struct Outcome {
  Pair pair;
  bool success = false;
  std::string failure;   // MatchResult::failure, or the error of a pair that could not be read
  bool error = false;    // the pair could not be read (an exception from Match)
  std::string method;    // the winning method
  int inliers = 0;
  double seconds = 0;    // wall time of the Match call
  double sift_seconds = 0;  // wall time of SIFT's whole `match` on the pair, in the same run
  std::optional<double> px;  // mean corner distance to the reference (success with a reference)
  bool has_reference = false;
  cv::Mat tile;          // the gallery picture (before the caption)
};

enum class Verdict { kRight, kFalseSuccess, kUnchecked, kFailure };

Verdict VerdictOf(const Outcome& o) {
  if (!o.success) return Verdict::kFailure;
  if (!o.has_reference) return Verdict::kUnchecked;
  return o.px && *o.px < kTolerancePx ? Verdict::kRight : Verdict::kFalseSuccess;
}

const char* VerdictText(Verdict v) {
  switch (v) {
    case Verdict::kRight: return "right";
    case Verdict::kFalseSuccess: return "false success";
    case Verdict::kUnchecked: return "no reference";
    case Verdict::kFailure: return "failure";
  }
  return "";
}

// The caption's word: PASS (right, or registered where no reference can check it), FALSE (a
// false success), FAIL.
const char* CaptionWord(Verdict v) {
  switch (v) {
    case Verdict::kRight:
    case Verdict::kUnchecked: return "PASS";
    case Verdict::kFalseSuccess: return "FALSE";
    case Verdict::kFailure: return "FAIL";
  }
  return "";
}

std::string Fixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

// ---- input ----

// The pairs of one folder, by k ascending. Files not named L{k}.* or R{k}.* are ignored.
std::vector<Pair> FindPairs(const std::string& dir) {
  Require(fs::exists(dir), dir, ": no such folder");
  Require(fs::is_directory(dir), dir, ": not a folder");
  fs::path canonical = fs::weakly_canonical(fs::path(dir));
  if (canonical.filename().empty()) canonical = canonical.parent_path();
  const std::string folder = canonical.filename().string();
  static const std::regex name_re("([LR])([0-9]+)\\.[^.]+");
  std::map<long long, std::string> left, right;
  std::map<long long, std::string> digits;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (!entry.is_regular_file()) continue;
    const std::string file = entry.path().filename().string();
    std::smatch m;
    if (!std::regex_match(file, m, name_re)) continue;
    const long long k = std::stoll(m[2].str());
    auto& side = m[1].str() == "L" ? left : right;
    if (side.count(k)) Fail(dir, ": two files for ", m[1].str(), k, ": ", fs::path(side[k]).filename().string(), " and ", file);
    side[k] = entry.path().string();
    digits[k] = m[2].str();
  }
  std::vector<Pair> pairs;
  for (const auto& [k, path0] : left) {
    Require(right.count(k), path0, ": no R", digits[k], ".* beside it to pair with");
    pairs.push_back({folder + "-L" + digits[k], path0, right[k]});
  }
  for (const auto& [k, path1] : right) Require(left.count(k), path1, ": no L", digits[k], ".* beside it to pair with");
  Require(!pairs.empty(), dir, ": no pairs (files named L1.* with R1.*, L2.* with R2.*, ...)");
  return pairs;
}

struct Reference {
  Homography H_1_from_0;
};

// The reference registrations of `path`, by pair name. Entries for pairs not run are ignored.
std::map<std::string, Reference> ReadReferences(const std::string& path, const std::vector<Pair>& pairs) {
  std::ifstream in(path);
  Require(in.good(), path, ": cannot read the reference file");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    Fail(path, ": not valid JSON (", e.what(), ")");
  }
  Require(j.is_object() && j.contains("pairs") && j["pairs"].is_object(), path,
          ": expected {\"pairs\": {NAME: {\"image0\", \"image1\", \"H_1_from_0\"}}}");
  std::map<std::string, Reference> out;
  for (const Pair& p : pairs) {
    if (!j["pairs"].contains(p.name)) continue;
    const nlohmann::json& e = j["pairs"][p.name];
    const std::string where = path + ": pairs." + p.name;
    Require(e.is_object() && e.contains("H_1_from_0"), where, ": no H_1_from_0");
    out[p.name] = {HomographyFromJson(e["H_1_from_0"], where + ".H_1_from_0")};
    // The reference names its files relative to its own folder; a different file name means it
    // describes another pair than the one found here.
    const std::pair<const char*, const std::string*> sides[] = {{"image0", &p.path0}, {"image1", &p.path1}};
    for (const auto& [key, file] : sides) {
      if (!e.contains(key) || !e[key].is_string()) continue;
      const std::string named = fs::path(e[key].get<std::string>()).filename().string();
      if (named != fs::path(*file).filename().string())
        std::cerr << "bench_real_pairs: warning: " << where << "." << key << " names " << named << ", the pair has "
                  << *file << "\n";
    }
  }
  return out;
}

// ---- pictures ----

// `image` scaled (up or down) to fit `box`, centred on a dark background of box's size.
cv::Mat Fit(const cv::Mat& image, const cv::Size& box) {
  cv::Mat out(box, CV_8UC3, cv::Scalar(32, 32, 32));
  if (image.empty()) return out;
  const double s = std::min(double(box.width) / image.cols, double(box.height) / image.rows);
  const cv::Size size(std::max(1, int(image.cols * s + 0.5)), std::max(1, int(image.rows * s + 0.5)));
  cv::Mat scaled;
  cv::resize(image, scaled, size, 0, 0, s < 1 ? cv::INTER_AREA : cv::INTER_LINEAR);
  scaled.copyTo(out(cv::Rect((box.width - size.width) / 2, (box.height - size.height) / 2, size.width, size.height)));
  return out;
}

// image0 and image1 at one height side by side with a small gap, dimmed: a pair not registered.
cv::Mat SideBySideDimmed(const cv::Mat& image0, const cv::Mat& image1) {
  const int h = std::max(image0.rows, image1.rows);
  auto at_height = [h](const cv::Mat& m) {
    cv::Mat out;
    cv::resize(m, out, cv::Size(std::max(1, int(double(m.cols) * h / m.rows + 0.5)), h), 0, 0, cv::INTER_AREA);
    return out;
  };
  const cv::Mat a = at_height(image0), b = at_height(image1);
  const int gap = std::max(2, h / 40);
  cv::Mat out(h, a.cols + gap + b.cols, CV_8UC3, cv::Scalar(0, 0, 0));
  a.copyTo(out(cv::Rect(0, 0, a.cols, h)));
  b.copyTo(out(cv::Rect(a.cols + gap, 0, b.cols, h)));
  out.convertTo(out, CV_8UC3, 0.4);
  return out;
}

// The picture of one pair as matched (before fitting): the overlay or the dimmed pair.
cv::Mat PairPicture(const MatchResult& r) {
  if (r.success) {
    // Squares of match's 64 px, larger on wide images so a thumbnail still shows them.
    const int tile = std::max(64, r.matched1.width() / 10);
    return CheckerboardOverlay(r.matched0.rgb, r.matched1.rgb, r.registration.homography.H, tile);
  }
  if (r.matched0.rgb.empty() || r.matched1.rgb.empty()) return {};
  return SideBySideDimmed(r.matched0.rgb, r.matched1.rgb);
}

// The largest scale <= `scale` at which `text` fits in `width` px.
double FitText(const std::string& text, double scale, int width) {
  int baseline = 0;
  const cv::Size s = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &baseline);
  return s.width <= width ? scale : scale * width / s.width;
}

void Text(cv::Mat& m, const std::string& text, cv::Point at, double scale, const cv::Scalar& colour, int width) {
  cv::putText(m, text, at, cv::FONT_HERSHEY_SIMPLEX, FitText(text, scale, width), colour, 1, cv::LINE_AA);
}

constexpr int kTileWidth = 240, kTileHeight = 240, kCaptionHeight = 54, kGap = 8, kHeaderHeight = 34;

// One tile with its caption strip: pair name; PASS / FAIL / FALSE and the method; inliers,
// seconds and px to the reference.
cv::Mat Tile(const Outcome& o) {
  cv::Mat out(kTileHeight + kCaptionHeight, kTileWidth, CV_8UC3, cv::Scalar(16, 16, 16));
  Fit(o.tile, {kTileWidth, kTileHeight}).copyTo(out(cv::Rect(0, 0, kTileWidth, kTileHeight)));
  const Verdict v = VerdictOf(o);
  const cv::Scalar white(235, 235, 235), grey(170, 170, 170);
  const cv::Scalar colour = v == Verdict::kRight       ? cv::Scalar(70, 200, 80)    // RGB green
                            : v == Verdict::kUnchecked ? cv::Scalar(90, 170, 230)   // blue: not checked
                            : v == Verdict::kFalseSuccess ? cv::Scalar(245, 150, 30)  // orange
                                                          : cv::Scalar(230, 60, 60);  // red
  const int w = kTileWidth - 10, y0 = kTileHeight;
  Text(out, o.pair.name, {5, y0 + 15}, 0.45, white, w);
  const std::string word = CaptionWord(v);
  cv::putText(out, word, {5, y0 + 32}, cv::FONT_HERSHEY_SIMPLEX, 0.5, colour, 2, cv::LINE_AA);
  int baseline = 0;
  const int word_w = cv::getTextSize(word, cv::FONT_HERSHEY_SIMPLEX, 0.5, 2, &baseline).width;
  const std::string detail = o.error ? "cannot read" : o.method;
  Text(out, detail, {12 + word_w, y0 + 32}, 0.4, grey, w - 7 - word_w);
  std::string numbers = std::to_string(o.inliers) + " inliers  " + Fixed(o.seconds, 1) + " s  ";
  numbers += o.px ? Fixed(*o.px, 1) + " px to ref" : o.has_reference ? "ref: -" : "no ref";
  Text(out, numbers, {5, y0 + 48}, 0.4, white, w);
  cv::rectangle(out, cv::Rect(0, 0, kTileWidth, out.rows), colour, 1);
  return out;
}

cv::Mat Gallery(const std::vector<Outcome>& outcomes, const std::string& header) {
  const int n = static_cast<int>(outcomes.size());
  const int cols = std::max(1, static_cast<int>(std::ceil(std::sqrt(double(n)))));
  const int rows = (n + cols - 1) / cols;
  const int tile_h = kTileHeight + kCaptionHeight;
  cv::Mat sheet(kHeaderHeight + rows * (tile_h + kGap) + kGap, cols * (kTileWidth + kGap) + kGap, CV_8UC3,
                cv::Scalar(0, 0, 0));
  Text(sheet, header, {kGap, 22}, 0.5, cv::Scalar(235, 235, 235), sheet.cols - 2 * kGap);
  for (int i = 0; i < n; ++i) {
    const int x = kGap + (i % cols) * (kTileWidth + kGap), y = kHeaderHeight + (i / cols) * (tile_h + kGap);
    Tile(outcomes[i]).copyTo(sheet(cv::Rect(x, y, kTileWidth, tile_h)));
  }
  return sheet;
}

// ---- tables ----

std::string MarkdownCell(std::string s) {
  std::string out;
  for (char c : s) {
    if (c == '|') out += "\\|";
    else if (c == '\n' || c == '\r') out += ' ';
    else out += c;
  }
  return out;
}

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

struct Totals {
  int pairs = 0, with_reference = 0, right = 0, false_successes = 0, failures = 0, unchecked = 0, errors = 0;
  double median_s = 0, worst_s = 0;
  std::string worst_pair;
  double median_sift_s = 0, median_ratio = 0, worst_ratio = 0;  // ratios: the default's time over SIFT's
};

Totals Count(const std::vector<Outcome>& outcomes) {
  Totals t;
  std::vector<double> seconds;
  for (const Outcome& o : outcomes) {
    ++t.pairs;
    t.with_reference += o.has_reference;
    t.errors += o.error;
    switch (VerdictOf(o)) {
      case Verdict::kRight: ++t.right; break;
      case Verdict::kFalseSuccess: ++t.false_successes; break;
      case Verdict::kUnchecked: ++t.unchecked; break;
      case Verdict::kFailure: ++t.failures; break;
    }
    seconds.push_back(o.seconds);
    if (o.seconds >= t.worst_s) t.worst_s = o.seconds, t.worst_pair = o.pair.name;
  }
  const auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    const size_t n = v.size();
    return n == 0 ? 0.0 : n % 2 ? v[n / 2] : (v[n / 2 - 1] + v[n / 2]) / 2;
  };
  std::vector<double> sift, ratios;
  for (const Outcome& o : outcomes) {
    sift.push_back(o.sift_seconds);
    if (o.sift_seconds > 0) ratios.push_back(o.seconds / o.sift_seconds);
  }
  t.median_s = median(seconds);
  t.median_sift_s = median(sift);
  t.median_ratio = t.median_sift_s > 0 ? t.median_s / t.median_sift_s : 0;
  for (const double r : ratios) t.worst_ratio = std::max(t.worst_ratio, r);
  return t;
}

std::string TotalsLine(const Totals& t) {
  std::ostringstream s;
  s << "registered within " << kTolerancePx << " px: " << t.right << " of " << t.pairs;
  if (t.with_reference != t.pairs) s << " (" << t.with_reference << " with a reference)";
  s << "; false successes: " << t.false_successes << "; failures: " << t.failures;
  if (t.unchecked) s << "; registered without a reference: " << t.unchecked;
  s << "; seconds: median " << Fixed(t.median_s, 1) << ", worst " << Fixed(t.worst_s, 1) << " (" << t.worst_pair
    << "); SIFT's whole match in the same run: median " << Fixed(t.median_sift_s, 2) << " s; the default's median "
    << Fixed(t.median_ratio, 1) << "x SIFT's, worst pair " << Fixed(t.worst_ratio, 1) << "x";
  return s.str();
}

std::string CpuName() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0 && line.find(':') != std::string::npos)
      return line.substr(line.find(':') + 2);
  return "unknown CPU";
}

std::string Markdown(const std::vector<Outcome>& outcomes, const Totals& totals, const std::string& setup,
                     const std::string& reference) {
  std::ostringstream s;
  s << "# Real pairs: `mapglue match` defaults\n\n" << setup << "\n\n";
  if (!reference.empty())
    s << "Reference: " << reference << " (checked by eye, good to a few pixels, not ground truth); right: mean corner "
      << "distance under " << kTolerancePx << " px in image0's pixels; a success farther is a false success.\n\n";
  s << "| pair | result | method | inliers | seconds | SIFT s | px to reference | verdict |\n";
  s << "|---|---|---|---:|---:|---:|---:|---|\n";
  for (const Outcome& o : outcomes) {
    const Verdict v = VerdictOf(o);
    const std::string result = o.success ? "registered" : (o.error ? "error: " : "failed: ") + o.failure;
    const std::string px = o.px ? Fixed(*o.px, 1) : o.has_reference ? "-" : "no reference";
    std::string verdict = VerdictText(v);
    if (v == Verdict::kFalseSuccess) verdict = "**FALSE SUCCESS**";
    s << "| " << o.pair.name << " | " << MarkdownCell(result) << " | " << (o.method.empty() ? "-" : MarkdownCell(o.method)) << " | " << o.inliers
      << " | " << Fixed(o.seconds, 1) << " | " << Fixed(o.sift_seconds, 2) << " | " << px << " | " << verdict
      << " |\n";
  }
  s << "\nTotals: " << TotalsLine(totals) << "\n";
  return s.str();
}

std::string Csv(const std::vector<Outcome>& outcomes) {
  std::ostringstream s;
  s << "pair,image0,image1,success,failure,method,inliers,seconds,sift_seconds,px_to_reference,verdict\n";
  for (const Outcome& o : outcomes) {
    s << CsvField(o.pair.name) << "," << CsvField(o.pair.path0) << "," << CsvField(o.pair.path1) << ","
      << (o.success ? 1 : 0) << "," << CsvField(o.failure) << "," << CsvField(o.method) << "," << o.inliers << ","
      << Fixed(o.seconds, 3) << "," << Fixed(o.sift_seconds, 3) << "," << (o.px ? Fixed(*o.px, 2) : "") << "," << VerdictText(VerdictOf(o)) << "\n";
  }
  return s.str();
}

// ---- main ----

// The fastest wall time of `runs` (>= 1) calls of `call`.
template <typename Call>
double FastestOf(int runs, Call&& call) {
  double best = std::numeric_limits<double>::infinity();
  for (int k = 0; k < runs; ++k) {
    Stopwatch watch;
    call();
    best = std::min(best, watch.seconds());
  }
  return best;
}

// Applies "NAME=VALUE" (the --set option) to `o`; an unknown name or a bad value is an error.
void SetOption(const std::string& assignment, MatchOptions* o, std::string* changed) {
  const size_t eq = assignment.find('=');
  Require(eq != std::string::npos, "--set ", assignment, ": expected NAME=VALUE");
  const std::string name = assignment.substr(0, eq), value = assignment.substr(eq + 1);
  *changed += ", " + assignment;
  if (name == "method") {
    o->method = value;
    return;
  }
  double v = 0;
  try {
    size_t used = 0;
    v = std::stod(value, &used);
    Require(used == value.size(), "");
  } catch (const std::exception&) {
    Fail("--set ", assignment, ": the value is not a number");
  }
  const int n = static_cast<int>(v);
  if (name == "max_side") o->max_side = n;
  else if (name == "max_keypoints") o->model.max_keypoints = n;
  else if (name == "rotations") o->rotations = n;
  else if (name == "stop_nfa") o->stop_nfa = v;
  else if (name == "orientation_scale") o->orientation_scale = v;
  else if (name == "orientation_keypoints") o->orientation_keypoints = n;
  else if (name == "rematch") o->rematch = n;
  else if (name == "refine") o->refine = n != 0;
  else if (name == "refine_points") o->refine_points = n != 0;
  else Fail("--set ", name, ": not a setting this benchmark changes (see its header)");
}

int Run(int argc, char** argv) {
  std::vector<std::string> dirs;
  std::string reference_path, out = "real-pairs-out", changed;
  int repeats = 2;
  MatchOptions options;  // `mapglue match`'s defaults, less what --set changes
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--set") {
      Require(i + 1 < argc, a, ": a value is required");
      SetOption(argv[++i], &options, &changed);
    } else if (a == "--repeats") {
      Require(i + 1 < argc, a, ": a value is required");
      repeats = std::atoi(argv[++i]);
      Require(repeats >= 1, "--repeats ", argv[i], ": expected a whole number of runs, 1 or more");
    } else if (a == "--reference" || a == "--out") {
      Require(i + 1 < argc, a, ": a value is required");
      (a == "--reference" ? reference_path : out) = argv[++i];
    } else if (a == "-h" || a == "--help") {
      std::cout << "usage: " << argv[0] << " DIR... [--reference FILE] [--out DIR] [--repeats N] [--set NAME=VALUE]...\n";
      return 0;
    } else {
      Require(a.rfind("--", 0) != 0, a, ": unknown option (usage: DIR... [--reference FILE] [--out DIR] [--repeats N] [--set NAME=VALUE]...)");
      dirs.push_back(a);
    }
  }
  Require(!dirs.empty(), "usage: ", argv[0], " DIR... [--reference FILE] [--out DIR] [--repeats N] [--set NAME=VALUE]...");
  Require(!out.empty(), "--out: an output folder is required");
  Require(!fs::exists(out) || fs::is_directory(out), out, ": exists and is not a folder");

  std::vector<Pair> pairs;
  for (const std::string& dir : dirs) {
    for (Pair& p : FindPairs(dir)) {
      for (const Pair& q : pairs) Require(q.name != p.name, p.path0, ": a second pair named ", p.name);
      pairs.push_back(std::move(p));
    }
  }
  const std::map<std::string, Reference> references =
      reference_path.empty() ? std::map<std::string, Reference>{} : ReadReferences(reference_path, pairs);

  options.Check();
  ImageMatcher matcher(options);  // its models load once, for all pairs
  MatchOptions sift_options;      // the baseline, timed on each pair right after the default
  sift_options.method = "sift";
  ImageMatcher sift(sift_options);
  std::vector<Outcome> outcomes;
  int threads = 0;
  for (size_t i = 0; i < pairs.size(); ++i) {
    Outcome o;
    o.pair = pairs[i];
    const auto ref = references.find(o.pair.name);
    o.has_reference = ref != references.end();
    Stopwatch watch;
    try {
      MatchResult r;
      o.seconds = FastestOf(repeats, [&] { r = matcher.Match(o.pair.path0, o.pair.path1); });
      threads = r.threads;
      o.success = r.success;
      o.failure = r.failure;
      o.method = r.method;
      o.inliers = r.num_inliers;
      if (r.success && o.has_reference) o.px = MeanCornerError(r.H, ref->second.H_1_from_0, r.matched0.original_size);
      try {
        o.tile = PairPicture(r);
      } catch (const Error& e) {  // a registration that cannot be drawn is still recorded
        std::cerr << "bench_real_pairs: " << o.pair.name << ": no picture (" << e.what() << ")\n";
      }
    } catch (const Error& e) {
      o.seconds = watch.seconds();
      o.error = true;
      o.failure = e.what();
    }
    std::cout << "[" << i + 1 << "/" << pairs.size() << "] " << o.pair.name << ": " << CaptionWord(VerdictOf(o))
              << " (" << VerdictText(VerdictOf(o)) << "), " << (o.method.empty() ? "-" : o.method) << ", " << o.inliers << " inliers, "
              << Fixed(o.seconds, 1) << " s"
              << (o.px ? ", " + Fixed(*o.px, 1) + " px to the reference" : std::string())
              << (o.success ? std::string() : ": " + o.failure) << std::endl;
    outcomes.push_back(std::move(o));
  }

  // SIFT's baseline after the default's runs, each pair its fastest of `repeats`: timed right after
  // a learned call, SIFT's whole match took up to 2x longer, depending on what that call left
  // behind (its heap, its threads), so every SIFT run but the first follows another SIFT run.
  for (Outcome& o : outcomes) {
    if (o.error) continue;
    try {
      o.sift_seconds = FastestOf(repeats, [&] { sift.Match(o.pair.path0, o.pair.path1); });
    } catch (const Error& e) {  // no baseline for this pair: it stays out of the ratios
      std::cerr << "bench_real_pairs: " << o.pair.name << ": SIFT's baseline failed (" << e.what() << ")\n";
      o.sift_seconds = 0;
    }
  }

  const Totals totals = Count(outcomes);
  const std::string setup = "Method " + options.method + ", max side " + std::to_string(options.max_side) + changed +
                            ", threads " + std::to_string(threads) + ", " + CpuName() +
                            "; seconds: the fastest of " + std::to_string(repeats) +
                            " wall times of ImageMatcher::Match (loading included, models loaded before).";
  const std::string header = "mapglue match defaults: " + std::to_string(totals.right) + " of " +
                             std::to_string(totals.pairs) + " within " + Fixed(kTolerancePx, 0) + " px of the reference, " +
                             std::to_string(totals.false_successes) + " false, " + std::to_string(totals.failures) +
                             " failed; median " + Fixed(totals.median_s, 1) + " s, worst " + Fixed(totals.worst_s, 1) +
                             " s";
  // table.md last: present, it says the set beside it is whole.
  OutputSet set(out, {"table.csv", "gallery.png", "table.md"});
  set.Write("table.csv", [&](const std::string& path) { WriteTextAtomically(path, Csv(outcomes)); });
  set.Write("gallery.png", [&](const std::string& path) { SaveImage(path, Gallery(outcomes, header)); });
  set.Write("table.md",
            [&](const std::string& path) { WriteTextAtomically(path, Markdown(outcomes, totals, setup, reference_path)); });
  set.Finish();
  std::cout << TotalsLine(totals) << "\nwrote " << out << "/table.md, table.csv, gallery.png\n";
  if (totals.errors) {
    std::cerr << "bench_real_pairs: " << totals.errors << " pair(s) could not be read (see table.md)\n";
    return 1;
  }
  return 0;
}

}  // namespace
}  // namespace mapglue

int main(int argc, char** argv) { return mapglue::bench::RunMain("bench_real_pairs", mapglue::Run, argc, argv); }
