#include "mapglue/core/files.h"

#include <gtest/gtest.h>

#include <csignal>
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

TEST(Files, StaleTemporariesOfAKilledWriterAreRemovedAndNothingElse) {
  const std::string dir = test::TempDir("files-stale");
  const std::string path = dir + "/georef.tif";
  WriteTextAtomically(path, "whole");
  for (const char* name : {".georef.tmp18614-4.tif", ".georef.tmp7-0.tif", ".georef.tmpX.tif", ".georef.tmp1-2.png",
                           ".other.tmp5-1.tif", "georef.tif.aux.xml"})
    std::ofstream(dir + "/" + name) << "x";
  RemoveStaleTemporaries(path);
  EXPECT_EQ(ReadText(path), "whole");
  EXPECT_FALSE(fs::exists(dir + "/.georef.tmp18614-4.tif"));
  EXPECT_FALSE(fs::exists(dir + "/.georef.tmp7-0.tif"));
  for (const char* kept : {".georef.tmpX.tif", ".georef.tmp1-2.png", ".other.tmp5-1.tif", "georef.tif.aux.xml"})
    EXPECT_TRUE(fs::exists(dir + "/" + kept)) << kept;
  RemoveStaleTemporaries(dir + "/missing/georef.tif");  // no folder: nothing to do, no error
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

TEST(OutputSet, RemovesAnEarlierRunsFilesAndWritesInOrder) {
  const std::string dir = test::TempDir("output-set");
  for (const char* name : {"a.txt", "b.txt", "result.json", "mine.txt"}) WriteTextAtomically(dir + "/" + name, "old");
  {
    OutputSet set(dir, {"a.txt", "b.txt", "result.json"});
    EXPECT_FALSE(fs::exists(dir + "/a.txt"));
    EXPECT_FALSE(fs::exists(dir + "/result.json"));
    EXPECT_TRUE(fs::exists(dir + "/mine.txt"));  // not a file of the set
    set.Write("a.txt", [](const std::string& path) { WriteTextAtomically(path, "new"); });
    set.Write("result.json", [](const std::string& path) { WriteTextAtomically(path, "{}"); });
    set.Finish();
    EXPECT_THROW(set.Path("other.txt"), Error);
  }
  EXPECT_EQ(ReadText(dir + "/a.txt"), "new");
  EXPECT_FALSE(fs::exists(dir + "/b.txt"));  // this run did not write it: the old one is gone too
  EXPECT_EQ(ReadText(dir + "/result.json"), "{}");
}

TEST(OutputSetDeathTest, ASignalWhileWritingLeavesNoneOfTheSet) {
  const std::string dir = test::TempDir("output-set-signal");
  WriteTextAtomically(dir + "/result.json", "old");
  // SIGTERM after the first file: the process ends by it, and neither file of the new set, nor the
  // old result.json, is left.
  EXPECT_EXIT(
      {
        OutputSet set(dir, {"matches.csv", "result.json"});
        set.Write("matches.csv", [](const std::string& path) { WriteTextAtomically(path, "x0\n"); });
        std::raise(SIGTERM);  // held: the write goes on
        set.Write("result.json", [](const std::string& path) { WriteTextAtomically(path, "{}"); });
        std::exit(0);
      },
      testing::KilledBySignal(SIGTERM), "");
  EXPECT_FALSE(fs::exists(dir + "/matches.csv"));
  EXPECT_FALSE(fs::exists(dir + "/result.json"));
  // A signal during the last write: the set is whole, then the process ends.
  EXPECT_EXIT(
      {
        OutputSet set(dir, {"matches.csv", "result.json"});
        set.Write("matches.csv", [](const std::string& path) { WriteTextAtomically(path, "x0\n"); });
        set.Write("result.json", [](const std::string& path) {
          WriteTextAtomically(path, "{}");
          std::raise(SIGTERM);
        });
        set.Finish();
        std::exit(0);
      },
      testing::KilledBySignal(SIGTERM), "");
  EXPECT_TRUE(fs::exists(dir + "/matches.csv"));
  EXPECT_TRUE(fs::exists(dir + "/result.json"));
}

}  // namespace
}  // namespace mapglue
