// JSON helpers shared by every writer of results: numbers that may be infinite, and 3 x 3 matrices.
#pragma once

#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

namespace mapglue {

// JSON has no infinity or NaN: non-finite numbers are written as null.
inline nlohmann::json NumberOrNull(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

// A homography (or any 3 x 3 matrix) as three rows of three numbers.
inline nlohmann::json HomographyJson(const cv::Matx33d& h) {
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < 3; ++r) rows.push_back({h(r, 0), h(r, 1), h(r, 2)});
  return rows;
}

}  // namespace mapglue
