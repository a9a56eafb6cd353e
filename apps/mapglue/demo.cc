#include "commands.h"
namespace mapglue::cli {
namespace {
class DemoCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override { return app.add_subcommand("demo", "Match a generated map/aerial pair"); }
  int Run() override { return 1; }
};
}  // namespace
std::unique_ptr<Command> MakeDemoCommand() { return std::make_unique<DemoCommand>(); }
}  // namespace mapglue::cli
