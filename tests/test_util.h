// Helpers shared by the test suites.
#pragma once

#include <gtest/gtest.h>

#include <string>

namespace mapglue::test {

// ../shared beside the checkout (or $MAPGLUE_SHARED); "" when absent.
std::string SharedDir();
// SharedDir()/data/<relative>, or "" when it does not exist.
std::string SharedData(const std::string& relative);
// A fresh empty folder under the system temp dir, removed at process exit.
std::string TempDir(const std::string& name);
// Runs a shell command, returns its exit status; stdout+stderr go to *output when non-null.
int RunCommand(const std::string& command, std::string* output = nullptr);

}  // namespace mapglue::test

// Skips the current test with a message when a shared data folder is absent.
#define MAPGLUE_REQUIRE_SHARED(var, relative)                                          \
  const std::string var = ::mapglue::test::SharedData(relative);                       \
  if (var.empty()) GTEST_SKIP() << "shared data " << (relative) << " is absent; skipped"
