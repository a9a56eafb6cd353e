#include "mapglue/core/files.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <csignal>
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

void RemoveStaleTemporaries(const std::string& path) {
  const fs::path target(path);
  const fs::path folder = target.has_parent_path() ? target.parent_path() : fs::path(".");
  const std::string prefix = "." + target.stem().string() + ".tmp", ext = target.extension().string();
  std::error_code ec;
  for (fs::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name.size() <= prefix.size() + ext.size() || name.compare(0, prefix.size(), prefix) != 0 ||
        name.compare(name.size() - ext.size(), ext.size(), ext) != 0)
      continue;
    const std::string tag = name.substr(prefix.size(), name.size() - prefix.size() - ext.size());  // <pid>-<n>
    if (tag.find_first_not_of("0123456789-") == std::string::npos) {
      std::error_code remove_ec;
      fs::remove(it->path(), remove_ec);
    }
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

namespace {
volatile std::sig_atomic_t g_output_signal = 0;
void HoldSignal(int signal) {
  g_output_signal = signal;
}
}  // namespace

OutputSet::OutputSet(const std::string& dir, std::vector<std::string> names) : dir_(dir), names_(std::move(names)) {
  std::error_code ec;
  fs::create_directories(dir_, ec);
  if (ec) Fail(dir_, ": cannot create folder: ", ec.message());
  Require(fs::is_directory(dir_), dir_, ": not a folder");
  g_output_signal = 0;
  old_int_ = std::signal(SIGINT, HoldSignal);
  old_term_ = std::signal(SIGTERM, HoldSignal);
  for (const auto& name : names_) {
    fs::remove(Path(name), ec);
    if (ec) Fail(Path(name), ": cannot remove the file of an earlier run: ", ec.message());
  }
}

OutputSet::~OutputSet() {
  std::signal(SIGINT, old_int_);
  std::signal(SIGTERM, old_term_);
}

std::string OutputSet::Path(const std::string& name) const {
  Require(std::find(names_.begin(), names_.end(), name) != names_.end(), "OutputSet: ", name,
          " is not a file of the set");
  return (fs::path(dir_) / name).string();
}

void OutputSet::ActOnSignal() {
  const int signal = g_output_signal;
  if (signal == 0) return;
  std::signal(SIGINT, old_int_);
  std::signal(SIGTERM, old_term_);
  std::raise(signal);  // the default action ends the process; a handler of the caller's runs
}

void OutputSet::Write(const std::string& name, const std::function<void(const std::string& path)>& write) {
  const std::string path = Path(name);
  if (g_output_signal != 0) {
    std::error_code ec;
    for (const auto& done : written_) fs::remove(Path(done), ec);
    written_.clear();
    ActOnSignal();
    Fail(dir_, ": interrupted by signal ", static_cast<int>(g_output_signal), " before ", name);
  }
  write(path);
  written_.push_back(name);
}

void OutputSet::Finish() {
  ActOnSignal();
}

}  // namespace mapglue
