// The subcommands of the CLI: one class per file, each declares its options and runs.
#pragma once

#include <CLI/CLI.hpp>
#include <memory>
#include <vector>

namespace mapglue::cli {

class Command {
 public:
  virtual ~Command() = default;
  // Declares the subcommand and its options on `app` (options bind to members).
  virtual CLI::App* Add(CLI::App& app) = 0;
  // Runs after a successful parse; returns the exit status. Throws mapglue::Error on bad input.
  virtual int Run() = 0;
};

std::unique_ptr<Command> MakeInfoCommand();
std::unique_ptr<Command> MakeEvalCommand();
std::unique_ptr<Command> MakeDemoCommand();
std::unique_ptr<Command> MakeExtractCommand();
std::unique_ptr<Command> MakeMatchCommand();
std::unique_ptr<Command> MakeRegisterCommand();
std::unique_ptr<Command> MakeAnnotateCommand();
std::unique_ptr<Command> MakeTrainCommand();
std::unique_ptr<Command> MakeSynthCommand();
std::unique_ptr<Command> MakeModelCommand();

}  // namespace mapglue::cli
