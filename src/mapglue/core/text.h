// Small string helpers.
#pragma once

#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <string>
#include <vector>

namespace mapglue {

// ASCII lower case (file extensions, option values).
inline std::string ToLower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// `s` without leading and trailing spaces, tabs and line ends.
inline std::string Trim(const std::string& s) {
  const auto begin = s.find_first_not_of(" \t\r\n");
  if (begin == std::string::npos) return "";
  return s.substr(begin, s.find_last_not_of(" \t\r\n") - begin + 1);
}

// Parses the whole of `text` as a double (strtod: "inf" and "nan" included); false when it is
// empty, has anything left over or is out of range.
inline bool ParseDouble(const std::string& text, double* value) {
  if (text.empty()) return false;
  errno = 0;
  char* end = nullptr;
  *value = std::strtod(text.c_str(), &end);
  return end == text.c_str() + text.size() && errno != ERANGE;
}

// The fields of `s` between separators ("a,,b" gives "a", "", "b"; "" gives one empty field).
inline std::vector<std::string> Split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string::size_type start = 0;
  while (true) {
    const auto pos = s.find(sep, start);
    out.push_back(s.substr(start, pos == std::string::npos ? std::string::npos : pos - start));
    if (pos == std::string::npos) return out;
    start = pos + 1;
  }
}

}  // namespace mapglue
