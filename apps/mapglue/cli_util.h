// Small helpers shared by the subcommands.
#pragma once

#include <nlohmann/json.hpp>

#include "mapglue/geometry/homography.h"

namespace mapglue::cli {

// A homography as JSON: three rows of three numbers.
inline nlohmann::json HomographyJson(const Homography& h) {
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < 3; ++r) rows.push_back({h(r, 0), h(r, 1), h(r, 2)});
  return rows;
}

}  // namespace mapglue::cli
