// Helpers shared by the test suites.
#pragma once

#include <gtest/gtest.h>

#include <nlohmann/json_fwd.hpp>
#include <random>
#include <string>
#include <vector>

#include "mapglue/core/safetensors.h"
#include "mapglue/geometry/homography.h"

namespace mapglue::test {

// ../shared beside the checkout (or $MAPGLUE_SHARED); "" when absent.
std::string SharedDir();
// SharedDir()/data/<relative>, or "" when it does not exist.
std::string SharedData(const std::string& relative);
// The parity fixture SharedDir()/fixtures/<name>: its path, or "" when it does not exist; the
// file, read once, or nullptr when it does not exist.
std::string SharedFixturePath(const std::string& name);
const SafeTensors* SharedFixture(const std::string& name);
// Why a test that needs <shared>/<relative> is skipped, naming where it was looked for.
std::string AbsentFromShared(const std::string& relative);
// A fresh empty folder under the system temp dir, removed at process exit.
std::string TempDir(const std::string& name);
// Runs a shell command, returns its exit status; stdout+stderr go to *output when non-null.
int RunCommand(const std::string& command, std::string* output = nullptr);

// Writes an 8-bit RGB (CV_8UC3) or gray image as a GeoTIFF with the geotransform (GDAL order) and
// the CRS of `epsg` (0: none), tiled when `tiled`; fails the test on error.
void WriteGeoTiff(const std::string& path, const cv::Mat& image, const std::vector<double>& geotransform, int epsg,
                  bool tiled = false);
// The WKT of an EPSG code (GDAL/PROJ).
std::string EpsgWkt(int epsg);

// h moved by displacing the four corners of an image of `size` (their images under h) by exactly
// `px` in directions drawn from `rng`.
Homography PerturbCorners(const Homography& h, const cv::Size& size, double px, std::mt19937_64& rng);

// The JSON file at `path` (an Error naming it when it cannot be read).
nlohmann::json ReadJson(const std::string& path);

}  // namespace mapglue::test

// Skips the current test with a message when a shared data folder is absent.
#define MAPGLUE_REQUIRE_SHARED(var, relative)                                          \
  const std::string var = ::mapglue::test::SharedData(relative);                       \
  if (var.empty()) GTEST_SKIP() << "shared data " << (relative) << " is absent; skipped"

// Skips the current test, naming the file, when the parity fixture `name` is absent; else `var`
// is the fixture.
#define MAPGLUE_REQUIRE_FIXTURE(var, name)                                      \
  const ::mapglue::SafeTensors* var = ::mapglue::test::SharedFixture(name);    \
  if (!var) GTEST_SKIP() << ::mapglue::test::AbsentFromShared(std::string("fixtures/") + (name))
