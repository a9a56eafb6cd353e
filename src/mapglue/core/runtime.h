// Process-wide runtime settings: threads for libtorch/OpenMP/OpenCV, and version information.
#pragma once

#include <string>
#include <vector>

namespace mapglue {

std::string Version();

// The cores the calling thread may run on (its CPU affinity: `taskset`, a container's cpuset),
// at least 1; every core of the machine where the affinity cannot be read.
int UsableCores();

// Installs the tensor cache (tensor_cache.h) and sets the thread counts of libtorch (intra- and
// inter-op), OpenMP/BLAS and OpenCV. `threads` <= 0 means: $MAPGLUE_THREADS when set (Error
// unless a whole number from 1 to 4096), else UsableCores() (more threads than cores would only
// make the OpenMP threads wait on each other). Safe to call more than once.
void InitRuntime(int threads = 0);

// Whether this CPU has native bfloat16 arithmetic (AMX-BF16 or AVX512-BF16, from /proc/cpuinfo).
bool CpuHasBFloat16();

// Whether a network runs in bfloat16 for a precision option ("fp32", "bf16" or "auto": bf16 on
// CPUs with native bf16 arithmetic, fp32 elsewhere and on GPUs).
bool UsesBFloat16(const std::string& precision, bool on_cpu);

// The threads libtorch computes with (results can depend on it: written beside them).
int Threads();

// Lines of "key: value" describing versions, threads, BLAS and devices (for `mapglue info`).
std::vector<std::pair<std::string, std::string>> RuntimeInfo();

}  // namespace mapglue
