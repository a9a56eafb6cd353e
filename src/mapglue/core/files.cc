#include "mapglue/core/files.h"

#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>

#include "mapglue/core/error.h"

namespace fs = std::filesystem;

namespace mapglue {

std::vector<char> ReadFileBytes(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) Fail(path, ": no such file");
  if (fs::is_directory(path, ec)) Fail(path, ": is a folder, not a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) Fail(path, ": cannot open for reading");
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  in.seekg(0, std::ios::beg);
  std::vector<char> bytes(static_cast<size_t>(size));
  if (size > 0 && !in.read(bytes.data(), size)) Fail(path, ": read failed");
  return bytes;
}

void WriteAtomically(const std::string& path, const std::function<void(const std::string&)>& write) {
  static std::atomic<int> counter{0};
  const fs::path target(path);
  if (target.has_parent_path()) {
    std::error_code ec;
    fs::create_directories(target.parent_path(), ec);
    if (ec) Fail(target.parent_path().string(), ": cannot create folder: ", ec.message());
  }
  const fs::path tmp = target.parent_path() /
                       ("." + target.stem().string() + ".tmp" + std::to_string(getpid()) + "-" +
                        std::to_string(counter++) + target.extension().string());
  try {
    write(tmp.string());
    std::error_code ec;
    fs::rename(tmp, target, ec);
    if (ec) Fail(path, ": cannot write (rename failed: ", ec.message(), ")");
  } catch (...) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw;
  }
}

void WriteTextAtomically(const std::string& path, const std::string& text) {
  WriteAtomically(path, [&](const std::string& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) Fail(path, ": cannot open for writing");
    out << text;
    out.close();
    if (!out) Fail(path, ": write failed (disk full?)");
  });
}

}  // namespace mapglue
