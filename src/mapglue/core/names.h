// Choosing among a fixed list of names (models, methods), with an error that lists them.
#pragma once

#include <algorithm>
#include <string>
#include <vector>

#include "mapglue/core/error.h"

namespace mapglue {

inline bool IsOneOf(const std::string& name, const std::vector<std::string>& names) {
  return std::find(names.begin(), names.end(), name) != names.end();
}

// Throws Error "unknown <what> 'name' (known: a, b, c)" unless `name` is one of `names`.
inline void RequireOneOf(const std::string& name, const std::vector<std::string>& names, const char* what) {
  if (IsOneOf(name, names)) return;
  std::string list;
  for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
  Fail("unknown ", what, " '", name, "' (known: ", list, ")");
}

}  // namespace mapglue
