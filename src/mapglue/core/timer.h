// Wall-clock timing.
#pragma once

#include <chrono>
#include <utility>

namespace mapglue {

class Stopwatch {
 public:
  Stopwatch() : start_(std::chrono::steady_clock::now()) {}
  double seconds() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); }
  void reset() { start_ = std::chrono::steady_clock::now(); }

 private:
  std::chrono::steady_clock::time_point start_;
};

// Runs f() and returns how long it took, in seconds.
template <typename F>
double TimeSeconds(F&& f) {
  Stopwatch watch;
  std::forward<F>(f)();
  return watch.seconds();
}

}  // namespace mapglue
