#include "mapglue/core/search_dirs.h"

#include <algorithm>
#include <mutex>

namespace mapglue {
namespace {

std::mutex& DirsMutex() {
  static std::mutex mutex;
  return mutex;
}

std::vector<std::string>& Dirs() {
  static std::vector<std::string> dirs;
  return dirs;
}

}  // namespace

void AddModelSearchDir(const std::string& dir) {
  if (dir.empty()) return;
  std::lock_guard<std::mutex> lock(DirsMutex());
  auto& dirs = Dirs();
  if (std::find(dirs.begin(), dirs.end(), dir) == dirs.end()) dirs.push_back(dir);
}

std::vector<std::string> ModelSearchDirs() {
  std::lock_guard<std::mutex> lock(DirsMutex());
  return Dirs();
}

}  // namespace mapglue
