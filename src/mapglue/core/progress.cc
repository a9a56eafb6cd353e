#include "mapglue/core/progress.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <string>

namespace mapglue {
namespace {

constexpr int kBarWidth = 24;
constexpr double kRedrawInterval = 0.1;  // seconds between redraws on a terminal

double Seconds(std::chrono::steady_clock::duration d) { return std::chrono::duration<double>(d).count(); }

std::string Duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const long s = std::lround(seconds);
  char buf[32];
  if (s >= 3600) {
    std::snprintf(buf, sizeof(buf), "%ld:%02ld:%02ld", s / 3600, (s / 60) % 60, s % 60);
  } else {
    std::snprintf(buf, sizeof(buf), "%ld:%02ld", s / 60, s % 60);
  }
  return buf;
}

std::string Rate(double per_second) {
  char buf[32];
  if (per_second >= 100) {
    std::snprintf(buf, sizeof(buf), "%.0f/s", per_second);
  } else if (per_second >= 1) {
    std::snprintf(buf, sizeof(buf), "%.1f/s", per_second);
  } else if (per_second > 0) {
    std::snprintf(buf, sizeof(buf), "%.1f s/it", 1.0 / per_second);
  } else {
    return "-/s";
  }
  return buf;
}

}  // namespace

Progress::Progress(std::string label, int64_t total, std::FILE* stream, double plain_interval_s)
    : label_(std::move(label)),
      total_(total),
      stream_(stream),
      interactive_(stream != nullptr && isatty(fileno(stream))),
      plain_interval_s_(plain_interval_s),
      start_(std::chrono::steady_clock::now()),
      last_print_(start_) {
  if (interactive_) Print(false);
}

Progress::~Progress() {
  try {
    Finish();
  } catch (...) {
  }
}

void Progress::Advance(int64_t n, const std::string& status) {
  if (finished_) return;
  done_ += n;
  if (!status.empty()) status_ = status;
  const double since = Seconds(std::chrono::steady_clock::now() - last_print_);
  if (since >= (interactive_ ? kRedrawInterval : plain_interval_s_)) Print(false);
}

void Progress::Finish(const std::string& status) {
  if (finished_) return;
  if (!status.empty()) status_ = status;
  Print(true);
  finished_ = true;
}

void Progress::Print(bool final_line) {
  if (stream_ == nullptr) return;
  const auto now = std::chrono::steady_clock::now();
  last_print_ = now;
  const double elapsed = Seconds(now - start_);
  const double rate = elapsed > 0 ? static_cast<double>(done_) / elapsed : 0.0;
  const bool known = total_ > 0;
  const double fraction = known ? std::clamp(static_cast<double>(done_) / total_, 0.0, 1.0) : 0.0;

  std::string line = label_;
  if (interactive_ && known) {
    const int filled = static_cast<int>(fraction * kBarWidth);
    line += " [" + std::string(filled, '#') + std::string(kBarWidth - filled, '.') + "]";
  } else if (!line.empty()) {
    line += ":";
  }
  line += " " + std::to_string(done_);
  if (known) {
    char pct[16];
    std::snprintf(pct, sizeof(pct), "%.0f%%", 100.0 * fraction);
    line += "/" + std::to_string(total_) + " " + pct;
  }
  line += "  " + Rate(rate);
  if (final_line) {
    line += "  in " + Duration(elapsed);
  } else if (known && rate > 0) {
    line += "  ETA " + Duration(static_cast<double>(total_ - done_) / rate);
  } else {
    line += "  " + Duration(elapsed);
  }
  if (!status_.empty()) line += "  " + status_;

  if (interactive_) {
    // Pad over the previous, possibly longer, line instead of using terminal escape codes.
    const size_t length = line.size();
    if (length < last_length_) line.append(last_length_ - length, ' ');
    last_length_ = final_line ? 0 : length;
    std::fprintf(stream_, "\r%s%s", line.c_str(), final_line ? "\n" : "");
  } else {
    std::fprintf(stream_, "%s\n", line.c_str());
  }
  std::fflush(stream_);
}

}  // namespace mapglue
