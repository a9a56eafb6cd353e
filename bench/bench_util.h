// Helpers shared by the benchmark programs.
#pragma once

#include <sys/resource.h>
#include <torch/torch.h>

#include <filesystem>
#include <map>
#include <string>

#include "mapglue/core/torch_util.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/io/image.h"

namespace mapglue::bench {

inline std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("mapglue-bench-" + name)).string();
}

// Peak resident memory of this process so far, MiB.
inline double PeakMemoryMiB() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss / 1024.0;
}

// A safetensors file with the seeded initial weights of a `Net` under `prefix` (speed does not
// depend on the values), written once per process.
template <typename Net>
const std::string& RandomWeights(const std::string& name, const std::string& prefix = "", bool half = false) {
  static std::map<std::string, std::string> files;
  std::string& path = files[name];
  if (path.empty()) {
    torch::manual_seed(0);
    Net net;
    SafeTensors file;
    SaveStateDict(*net, &file, prefix, half);
    path = TempPath(name + ".safetensors");
    WriteSafetensors(path, file);
  }
  return path;
}

// The generated aerial image of a scene of `size`.
inline Image AerialScene(const cv::Size& size) {
  SceneOptions o;
  o.size = size;
  return ImageFromRgb(GenerateScene(o).aerial);
}

}  // namespace mapglue::bench
