#include "mapglue/core/runtime.h"

#include <gdal.h>
#include <torch/torch.h>

#include <ATen/Parallel.h>
#include <cerrno>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <sched.h>
#include <opencv2/core.hpp>
#include <opencv2/core/utility.hpp>
#include <sstream>
#include <thread>

#include "mapglue/core/error.h"
#include "mapglue/core/tensor_cache.h"
#include "mapglue_build_info.h"


namespace mapglue {

std::string Version() { return MAPGLUE_VERSION; }

int UsableCores() {
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof(set), &set) == 0 && CPU_COUNT(&set) > 0) return CPU_COUNT(&set);
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

void InitRuntime(int threads) {
  InstallTensorCache();
  if (threads <= 0) {
    const char* env = std::getenv("MAPGLUE_THREADS");
    threads = 0;
    if (env && *env) {
      char* end = nullptr;
      errno = 0;
      const long n = std::strtol(env, &end, 10);
      Require(*end == '\0' && errno == 0 && n >= 1 && n <= 4096, "MAPGLUE_THREADS must be a whole number of threads ",
              "from 1 to 4096 (unset: every core this process may run on), not '", env, "'");
      threads = static_cast<int>(n);
    }
    if (threads <= 0) threads = UsableCores();
  }
  torch::set_num_threads(threads);
  // Inter-op threads can only be set once, before any inter-op work starts.
  static std::once_flag interop_once;
  std::call_once(interop_once, [&] {
    try {
      torch::set_num_interop_threads(threads);
    } catch (const std::exception&) {
    }
  });
  cv::setNumThreads(threads);
}

bool CpuHasBFloat16() {
  static const bool has = [] {
    std::ifstream cpuinfo("/proc/cpuinfo");
    std::string line;
    while (std::getline(cpuinfo, line))
      if (line.rfind("flags", 0) == 0)
        return line.find(" amx_bf16") != std::string::npos || line.find(" avx512_bf16") != std::string::npos;
    return false;
  }();
  return has;
}

bool UsesBFloat16(const std::string& precision, bool on_cpu) {
  return precision == "bf16" || (precision == "auto" && on_cpu && CpuHasBFloat16());
}

int Threads() { return torch::get_num_threads(); }

namespace {
// The BLAS line of libtorch's build configuration ("BLAS_INFO=open", ...).
std::string TorchBlas() {
  std::istringstream config(at::show_config());
  std::string line, blas = "unknown";
  while (std::getline(config, line)) {
    const auto pos = line.find("BLAS_INFO=");
    if (pos != std::string::npos) {
      blas = line.substr(pos + 10);
      const auto end = blas.find(',');
      if (end != std::string::npos) blas = blas.substr(0, end);
    }
  }
  return blas;
}
// The BLAS shared library actually loaded into this process (libtorch links the generic libblas.so.3,
// which Debian's alternatives point at OpenBLAS when libopenblas0-openmp is installed).
std::string LoadedBlas() {
  std::ifstream maps("/proc/self/maps");
  std::string line, found;
  while (std::getline(maps, line)) {
    const auto pos = line.find('/');
    if (pos == std::string::npos) continue;
    const std::string path = line.substr(pos);
    if (path.find("blas") != std::string::npos && found.find(path) == std::string::npos)
      found += (found.empty() ? "" : ", ") + path;
  }
  return found.empty() ? "none loaded" : found;
}

}  // namespace

std::vector<std::pair<std::string, std::string>> RuntimeInfo() {
  std::vector<std::pair<std::string, std::string>> info;
  info.emplace_back("mapglue", Version());
  info.emplace_back("libtorch", TORCH_VERSION);
  info.emplace_back("opencv", CV_VERSION);
  info.emplace_back("gdal", GDALVersionInfo("RELEASE_NAME"));
  info.emplace_back("cores", std::to_string(std::thread::hardware_concurrency()) + " (" +
                                 std::to_string(UsableCores()) + " this process may run on)");
  info.emplace_back("torch threads", std::to_string(torch::get_num_threads()) + " intra-op, " +
                                         std::to_string(torch::get_num_interop_threads()) + " inter-op");
  info.emplace_back("opencv threads", std::to_string(cv::getNumThreads()));
  info.emplace_back("torch BLAS", TorchBlas() + " interface; loaded: " + LoadedBlas());
  const char* omp = std::getenv("OMP_NUM_THREADS");
  info.emplace_back("OMP_NUM_THREADS", omp ? omp : "(unset)");
  std::string devices = "cpu";
  if (torch::cuda::is_available()) devices += ", cuda x" + std::to_string(torch::cuda::device_count());
  info.emplace_back("devices", devices);
  return info;
}

}  // namespace mapglue
