// The commands the README and docs/ show are the program's: every `./build/mapglue SUB ...` line
// of their sh blocks names a subcommand that exists, and every --flag on it is one that
// `mapglue SUB --help` lists. The quick starts that need only what the checkout holds (the demo,
// the configuration dump) are also run as written.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "mapglue/pipeline/model.h"
#include "mapglue_build_info.h"
#include "test_util.h"

namespace mapglue {
namespace {

namespace fs = std::filesystem;

struct DocumentedCommand {
  std::string file;
  int line = 0;
  std::string text;  // the command, continuation lines joined
};

// Every `./build/mapglue ...` command inside the ```sh blocks of `path`.
std::vector<DocumentedCommand> CommandsIn(const std::string& path) {
  std::ifstream in(path);
  std::vector<DocumentedCommand> out;
  std::string line;
  bool in_sh = false;
  int number = 0;
  DocumentedCommand pending;
  while (std::getline(in, line)) {
    ++number;
    if (line.rfind("```", 0) == 0) {
      in_sh = !in_sh && line.find("sh") == 3;
      continue;
    }
    if (!in_sh) continue;
    const std::string code = line.substr(0, line.find(" #"));  // drop a trailing comment
    if (pending.text.empty()) {
      const size_t at = code.find("./build/mapglue ");
      if (at == std::string::npos) continue;
      pending = {path, number, code.substr(at + std::string("./build/mapglue ").size())};
    } else {
      pending.text += " " + code;
    }
    if (!pending.text.empty() && pending.text.back() == '\\') {
      pending.text.pop_back();
      continue;
    }
    // Several commands joined by && or ; on one line: keep the mapglue one.
    for (const char* sep : {" && ", " ; ", " | "}) pending.text = pending.text.substr(0, pending.text.find(sep));
    out.push_back(pending);
    pending = {};
  }
  return out;
}

std::vector<std::string> Words(const std::string& text) {
  std::istringstream in(text);
  std::vector<std::string> words;
  for (std::string w; in >> w;) words.push_back(w);
  return words;
}

// The help text of `mapglue SUB...` (cached).
const std::string& Help(const std::string& sub) {
  static std::map<std::string, std::string> cache;
  auto found = cache.find(sub);
  if (found != cache.end()) return found->second;
  std::string out;
  test::RunCommand(std::string(MAPGLUE_CLI) + " " + sub + " --help", &out);
  return cache.emplace(sub, out).first->second;
}

TEST(DocumentedCommands, EveryMapglueCommandAndFlagInTheDocsExists) {
  std::vector<std::string> files{std::string(MAPGLUE_SOURCE_DIR) + "/README.md"};
  for (const auto& e : fs::directory_iterator(std::string(MAPGLUE_SOURCE_DIR) + "/docs"))
    if (e.path().extension() == ".md") files.push_back(e.path().string());
  int checked = 0;
  for (const std::string& file : files) {
    for (const DocumentedCommand& c : CommandsIn(file)) {
      const std::vector<std::string> words = Words(c.text);
      ASSERT_FALSE(words.empty()) << c.file << ":" << c.line;
      std::string sub = words[0];
      // annotate and model-style commands with their own subcommands.
      if (words.size() > 1 && sub == "annotate") sub += " " + words[1];
      const std::string& help = Help(sub);
      EXPECT_EQ(help.find("The following argument was not expected"), std::string::npos)
          << c.file << ":" << c.line << ": `mapglue " << sub << "` is not a command";
      for (const std::string& w : words) {
        if (w.rfind("--", 0) != 0 || w == "--") continue;
        const std::string flag = w.substr(0, w.find('='));
        EXPECT_NE(help.find(flag), std::string::npos)
            << c.file << ":" << c.line << ": `mapglue " << sub << "` has no " << flag << " (" << c.text << ")";
      }
      ++checked;
    }
  }
  EXPECT_GT(checked, 20) << "the docs should show the program's commands";
}

// The reader and the check see a command as the docs write it, and a flag the program lacks.
TEST(DocumentedCommands, TheCheckReadsContinuationsAndCatchesAMissingFlag) {
  const std::string path = test::TempDir("documented") + "/doc.md";
  std::ofstream(path) << "text\n```sh\n./build/mapglue match a.png b.png \\\n    --out o --no-such-flag  # note\n"
                         "ls && ./build/mapglue info\n```\n```python\n./build/mapglue ignored\n```\n";
  const std::vector<DocumentedCommand> commands = CommandsIn(path);
  ASSERT_EQ(commands.size(), 2u);
  EXPECT_EQ(commands[0].line, 3);
  EXPECT_EQ(Words(commands[0].text).back(), "--no-such-flag");
  EXPECT_EQ(commands[1].text, "info");
  EXPECT_NE(Help("match").find("--out"), std::string::npos);
  EXPECT_EQ(Help("match").find("--no-such-flag"), std::string::npos);
}

// The README's first command and the training quick start's first line, as written.
TEST(DocumentedCommands, TheQuickStartsThatNeedOnlyTheCheckoutRun) {
  if (DefaultModelPath("fastmapglue").empty()) GTEST_SKIP() << "weights/fastmapglue.safetensors is absent; skipped";
  const std::string dir = test::TempDir("quick-start");
  std::string out;
  EXPECT_EQ(test::RunCommand("cd " + dir + " && " + MAPGLUE_CLI + " demo --out demo-out", &out), 0) << out;
  for (const char* file : {"matches.png", "overlay.png", "result.json"})
    EXPECT_TRUE(fs::exists(dir + "/demo-out/" + file)) << file;
  EXPECT_EQ(test::RunCommand("cd " + dir + " && " + MAPGLUE_CLI + " train --print-config > my.json", &out), 0) << out;
  EXPECT_GT(fs::file_size(dir + "/my.json"), 100u);
}

}  // namespace
}  // namespace mapglue
