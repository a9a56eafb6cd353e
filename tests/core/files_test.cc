#include "mapglue/core/files.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <stdexcept>

#include "mapglue/core/error.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace mapglue {
namespace {

std::string ReadText(const std::string& path) {
  const std::vector<char> bytes = ReadFileBytes(path);
  return std::string(bytes.begin(), bytes.end());
}

size_t CountEntries(const std::string& dir) {
  return static_cast<size_t>(std::distance(fs::directory_iterator(dir), fs::directory_iterator()));
}

TEST(Files, WriteAtomicallyWritesContentAndLeavesNoTemp) {
  const std::string dir = test::TempDir("files-atomic");
  const std::string path = dir + "/sub/out.json";  // the parent folder is created
  std::string seen_tmp;
  WriteAtomically(path, [&](const std::string& tmp) {
    seen_tmp = tmp;
    EXPECT_EQ(fs::path(tmp).extension(), ".json");
    EXPECT_EQ(fs::path(tmp).parent_path(), fs::path(path).parent_path());
    std::ofstream(tmp) << "hello";
  });
  EXPECT_EQ(ReadText(path), "hello");
  EXPECT_FALSE(fs::exists(seen_tmp));
  EXPECT_EQ(CountEntries(dir + "/sub"), 1u);

  WriteTextAtomically(path, "replaced");
  EXPECT_EQ(ReadText(path), "replaced");
  EXPECT_EQ(CountEntries(dir + "/sub"), 1u);
}

TEST(Files, FailedWriteKeepsOldContent) {
  const std::string dir = test::TempDir("files-fail");
  const std::string path = dir + "/out.txt";
  WriteTextAtomically(path, "old");
  std::string seen_tmp;
  EXPECT_THROW(WriteAtomically(path,
                               [&](const std::string& tmp) {
                                 seen_tmp = tmp;
                                 std::ofstream(tmp) << "partial new";
                                 throw std::runtime_error("writer failed");
                               }),
               std::runtime_error);
  EXPECT_EQ(ReadText(path), "old");
  EXPECT_FALSE(seen_tmp.empty());
  EXPECT_FALSE(fs::exists(seen_tmp));
  EXPECT_EQ(CountEntries(dir), 1u);

  // A writer failing before creating anything does not create the target either.
  EXPECT_THROW(WriteAtomically(dir + "/never.txt", [](const std::string&) { Fail("nope"); }), Error);
  EXPECT_FALSE(fs::exists(dir + "/never.txt"));
}

TEST(Files, ReadFileBytesErrorsNameThePath) {
  const std::string dir = test::TempDir("files-read");
  try {
    ReadFileBytes(dir + "/absent.bin");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("absent.bin"), std::string::npos);
  }
  try {
    ReadFileBytes(dir);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("folder"), std::string::npos);
  }
  WriteTextAtomically(dir + "/empty.bin", "");
  EXPECT_TRUE(ReadFileBytes(dir + "/empty.bin").empty());
}

}  // namespace
}  // namespace mapglue
