// A progress bar for long work. On a terminal it redraws one line; otherwise (logs, CI) it prints
// a plain line at most every `plain_interval_s` seconds and at the end.
#pragma once

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <string>

namespace mapglue {

class Progress {
 public:
  // `total` <= 0 means unknown. Writes to `stream` (stderr by default).
  Progress(std::string label, int64_t total, std::FILE* stream = stderr, double plain_interval_s = 10.0);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  // Advances by `n`; `status` is shown after the counts (e.g. "loss 0.53").
  void Advance(int64_t n = 1, const std::string& status = "");
  // Prints the final line (called by the destructor when not called before).
  void Finish(const std::string& status = "");

  bool interactive() const { return interactive_; }
  int64_t done() const { return done_; }

 private:
  void Print(bool final_line);

  std::string label_;
  int64_t total_;
  int64_t done_ = 0;
  std::string status_;
  std::FILE* stream_;
  bool interactive_;
  bool finished_ = false;
  double plain_interval_s_;
  size_t last_length_ = 0;  // length of the last interactive line, to blank its tail
  std::chrono::steady_clock::time_point start_, last_print_;
};

}  // namespace mapglue
