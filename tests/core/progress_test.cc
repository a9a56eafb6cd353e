#include "mapglue/core/progress.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <thread>

namespace mapglue {
namespace {

std::string ReadAll(std::FILE* f) {
  std::fflush(f);
  std::rewind(f);
  std::string text;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof(buf), f)) > 0) text.append(buf, n);
  return text;
}

std::string LastLine(const std::string& text) {
  std::string t = text;
  while (!t.empty() && t.back() == '\n') t.pop_back();
  const size_t pos = t.rfind('\n');
  return pos == std::string::npos ? t : t.substr(pos + 1);
}

TEST(Progress, PlainOutputWhenNotATerminal) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    Progress progress("pairs", 50, f, 3600.0);
    EXPECT_FALSE(progress.interactive());
    for (int i = 0; i < 50; ++i) progress.Advance(1, "loss 0.5");
    EXPECT_EQ(progress.done(), 50);
    progress.Finish("done ok");
    progress.Finish("twice");  // a second Finish prints nothing
  }
  const std::string text = ReadAll(f);
  std::fclose(f);
  EXPECT_EQ(text.find('\r'), std::string::npos) << text;
  EXPECT_EQ(text.find('\x1b'), std::string::npos) << text;
  // The long interval suppressed every intermediate line: only the final one is printed.
  const std::string last = LastLine(text);
  EXPECT_EQ(text, last + "\n");
  EXPECT_NE(last.find("pairs"), std::string::npos) << last;
  EXPECT_NE(last.find("50/50"), std::string::npos) << last;
  EXPECT_NE(last.find("100%"), std::string::npos) << last;
  EXPECT_NE(last.find("done ok"), std::string::npos) << last;
  EXPECT_EQ(last.find("twice"), std::string::npos) << last;
}

TEST(Progress, PlainLinesAreThrottled) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    Progress progress("tiles", 4, f, 0.05);
    progress.Advance();
    std::this_thread::sleep_for(std::chrono::milliseconds(80));
    progress.Advance();  // after the interval: one intermediate line
    progress.Advance();  // right after it: none
    progress.Advance();
  }  // the destructor prints the final line
  const std::string text = ReadAll(f);
  std::fclose(f);
  EXPECT_EQ(text.find('\r'), std::string::npos);
  int lines = 0;
  for (char c : text) lines += c == '\n';
  EXPECT_EQ(lines, 2) << text;
  EXPECT_NE(text.find("2/4"), std::string::npos) << text;
  EXPECT_NE(LastLine(text).find("4/4"), std::string::npos) << text;
}

TEST(Progress, UnknownTotal) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    Progress progress("items", 0, f);
    progress.Advance(7);
  }
  const std::string text = ReadAll(f);
  std::fclose(f);
  EXPECT_NE(text.find("items: 7"), std::string::npos) << text;
  EXPECT_EQ(text.find('%'), std::string::npos) << text;
}

}  // namespace
}  // namespace mapglue
