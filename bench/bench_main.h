// The main() of a benchmark program that takes plain arguments: runs `run` and turns an exception
// into a message naming the program and exit status 1.
#pragma once

#include <cstdio>
#include <exception>

namespace mapglue::bench {

inline int RunMain(const char* program, int (*run)(int, char**), int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", program, e.what());
    return 1;
  }
}

}  // namespace mapglue::bench
