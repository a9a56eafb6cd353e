// mapglue: the command-line program. Each subcommand lives in its own file.
#include <CLI/CLI.hpp>
#include <iostream>
#include <utility>

#include "commands.h"
#include "mapglue/core/error.h"
#include "mapglue/core/runtime.h"

int main(int argc, char** argv) {
  using namespace mapglue::cli;
  CLI::App app{"mapglue: multimodal remote-sensing image matching (MapGlue / FastMapGlue)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", mapglue::Version());

  std::vector<std::unique_ptr<Command>> commands;
  commands.push_back(MakeMatchCommand());
  commands.push_back(MakeRegisterCommand());
  commands.push_back(MakeInfoCommand());
  commands.push_back(MakeEvalCommand());
  commands.push_back(MakeDemoCommand());
  commands.push_back(MakeExtractCommand());
  commands.push_back(MakeAnnotateCommand());
  commands.push_back(MakeTrainCommand());
  commands.push_back(MakeSynthCommand());
  commands.push_back(MakeModelCommand());
  std::vector<std::pair<CLI::App*, Command*>> subcommands;
  for (auto& command : commands) subcommands.emplace_back(command->Add(app), command.get());

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // CLI11 prints the message (or the help); its own codes (104, 105, ...) become the
    // documented 1 for every usage error, 0 for --help and --version.
    return app.exit(e) == 0 ? 0 : 1;
  }
  try {
    mapglue::InitRuntime();
    for (auto& [sub, command] : subcommands)
      if (sub->parsed()) return command->Run();
  } catch (const mapglue::Error& e) {
    std::cerr << "mapglue: error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "mapglue: internal error: " << e.what() << "\n";
    return 2;
  }
  return 0;
}
