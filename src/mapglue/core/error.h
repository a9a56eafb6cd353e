// The one error type of mapglue, and helpers to raise it.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace mapglue {

// Thrown for every user-actionable problem: bad input files, bad options, failed I/O.
// The message names the file or option and says what is wrong.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

namespace detail {
template <typename... Args>
std::string Concat(Args&&... args) {
  std::ostringstream os;
  (os << ... << std::forward<Args>(args));
  return os.str();
}
}  // namespace detail

// Throws Error with the streamed arguments as its message.
template <typename... Args>
[[noreturn]] void Fail(Args&&... args) {
  throw Error(detail::Concat(std::forward<Args>(args)...));
}

// Throws Error with the streamed arguments unless `condition` holds.
template <typename... Args>
void Require(bool condition, Args&&... args) {
  if (!condition) Fail(std::forward<Args>(args)...);
}

}  // namespace mapglue
