// JSON helpers shared by every writer of results: numbers that may be infinite, and 3 x 3 matrices.
#pragma once

#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>

#include "mapglue/core/error.h"

namespace mapglue {

// JSON has no infinity or NaN: non-finite numbers are written as null.
inline nlohmann::json NumberOrNull(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

// A homography (or any 3 x 3 matrix) as three rows of three numbers.
// [x, y, width, height].
inline nlohmann::json RectJson(const cv::Rect& r) { return {r.x, r.y, r.width, r.height}; }

inline nlohmann::json HomographyJson(const cv::Matx33d& h) {
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < 3; ++r) rows.push_back({h(r, 0), h(r, 1), h(r, 2)});
  return rows;
}

// The inverse of HomographyJson. Throws Error starting with `where` unless `j` is 3 rows of 3 numbers.
inline cv::Matx33d HomographyFromJson(const nlohmann::json& j, const std::string& where) {
  Require(j.is_array() && j.size() == 3, where, ": expected a 3x3 matrix (3 rows of 3 numbers)");
  cv::Matx33d h;
  for (int r = 0; r < 3; ++r) {
    Require(j[r].is_array() && j[r].size() == 3, where, ": expected a 3x3 matrix (3 rows of 3 numbers)");
    for (int c = 0; c < 3; ++c) {
      Require(j[r][c].is_number(), where, ": matrix entry (", r, ", ", c, ") is not a number");
      h(r, c) = j[r][c].get<double>();
    }
  }
  return h;
}

}  // namespace mapglue
