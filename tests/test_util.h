// Helpers shared by the test suites.
#pragma once

#include <gtest/gtest.h>

#include <random>
#include <string>

#include "mapglue/geometry/homography.h"

namespace mapglue::test {

// ../shared beside the checkout (or $MAPGLUE_SHARED); "" when absent.
std::string SharedDir();
// SharedDir()/data/<relative>, or "" when it does not exist.
std::string SharedData(const std::string& relative);
// A fresh empty folder under the system temp dir, removed at process exit.
std::string TempDir(const std::string& name);
// Runs a shell command, returns its exit status; stdout+stderr go to *output when non-null.
int RunCommand(const std::string& command, std::string* output = nullptr);

// h moved by displacing the four corners of an image of `size` (their images under h) by exactly
// `px` in directions drawn from `rng`.
Homography PerturbCorners(const Homography& h, const cv::Size& size, double px, std::mt19937_64& rng);

}  // namespace mapglue::test

// Skips the current test with a message when a shared data folder is absent.
#define MAPGLUE_REQUIRE_SHARED(var, relative)                                          \
  const std::string var = ::mapglue::test::SharedData(relative);                       \
  if (var.empty()) GTEST_SKIP() << "shared data " << (relative) << " is absent; skipped"
