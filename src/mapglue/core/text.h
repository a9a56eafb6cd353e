// Small string helpers.
#pragma once

#include <cctype>
#include <string>

namespace mapglue {

// ASCII lower case (file extensions, option values).
inline std::string ToLower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

}  // namespace mapglue
