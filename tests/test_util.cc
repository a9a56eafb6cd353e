#include "test_util.h"

#include "mapglue_build_info.h"

#include <unistd.h>

#include <array>
#include <cstdio>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <vector>

namespace fs = std::filesystem;

namespace mapglue::test {

std::string SharedDir() {
  const char* env = std::getenv("MAPGLUE_SHARED");
  const std::string dir = env ? env : MAPGLUE_SHARED_DIR;
  return fs::is_directory(dir) ? dir : "";
}

std::string SharedData(const std::string& relative) {
  const std::string shared = SharedDir();
  if (shared.empty()) return "";
  const fs::path p = fs::path(shared) / "data" / relative;
  return fs::exists(p) ? p.string() : "";
}

std::string TempDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() /
                       ("mapglue-test-" + std::to_string(getpid()) + "-" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

int RunCommand(const std::string& command, std::string* output) {
  std::FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (!pipe) return -1;
  std::array<char, 4096> buffer{};
  std::string text;
  size_t n;
  while ((n = std::fread(buffer.data(), 1, buffer.size(), pipe)) > 0) text.append(buffer.data(), n);
  const int status = pclose(pipe);
  if (output) *output = text;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

Homography PerturbCorners(const Homography& h, const cv::Size& size, double px, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> angle(0, 2 * CV_PI);
  std::vector<cv::Point2f> a, b;
  for (const auto& c : Corners(size)) {
    const cv::Point2d q = Project(h, c);
    const double t = angle(rng);
    a.emplace_back(static_cast<float>(c.x), static_cast<float>(c.y));
    b.emplace_back(static_cast<float>(q.x + px * std::cos(t)), static_cast<float>(q.y + px * std::sin(t)));
  }
  return Homography(cv::getPerspectiveTransform(a, b).ptr<double>());
}

}  // namespace mapglue::test
