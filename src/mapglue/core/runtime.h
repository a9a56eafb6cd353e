// Process-wide runtime settings: threads for libtorch/OpenMP/OpenCV, and version information.
#pragma once

#include <string>
#include <vector>

namespace mapglue {

std::string Version();

// Sets the thread counts of libtorch (intra- and inter-op), OpenMP/BLAS and OpenCV. `threads` <= 0
// means: $MAPGLUE_THREADS when set (Error unless a whole number from 1 to 4096), else every core.
// Safe to call more than once.
void InitRuntime(int threads = 0);

// The threads libtorch computes with (results can depend on it: written beside them).
int Threads();

// Lines of "key: value" describing versions, threads, BLAS and devices (for `mapglue info`).
std::vector<std::pair<std::string, std::string>> RuntimeInfo();

}  // namespace mapglue
