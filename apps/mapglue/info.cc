// `mapglue info`: versions, threads, BLAS and devices.
#include <iomanip>
#include <iostream>

#include "commands.h"
#include "mapglue/core/runtime.h"

namespace mapglue::cli {
namespace {

class InfoCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override {
    return app.add_subcommand("info", "Print versions, threads, BLAS and devices");
  }
  int Run() override {
    for (const auto& [key, value] : RuntimeInfo())
      std::cout << std::left << std::setw(16) << (key + ":") << value << "\n";
    return 0;
  }
};

}  // namespace

std::unique_ptr<Command> MakeInfoCommand() { return std::make_unique<InfoCommand>(); }

}  // namespace mapglue::cli
