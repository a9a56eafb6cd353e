// Small filesystem helpers: reading whole files and writing outputs atomically.
#pragma once

#include <functional>
#include <string>
#include <vector>

namespace mapglue {

// Reads a whole file; throws Error naming the file when it is missing or unreadable.
std::vector<char> ReadFileBytes(const std::string& path);

// Writes `path` atomically: `write` receives a temporary path in the same folder (with the same
// extension, so format-by-extension writers such as cv::imwrite work), which is renamed onto
// `path` once `write` returns. On an exception the temporary file is removed and `path` is
// untouched. Creates missing parent folders.
void WriteAtomically(const std::string& path, const std::function<void(const std::string& tmp)>& write);

// Writes `text` to `path` atomically.
void WriteTextAtomically(const std::string& path, const std::string& text);

}  // namespace mapglue
