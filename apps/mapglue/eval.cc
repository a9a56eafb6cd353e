#include "commands.h"
namespace mapglue::cli {
namespace {
class EvalCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override { return app.add_subcommand("eval", "Run the paper's benchmark"); }
  int Run() override { return 1; }
};
}  // namespace
std::unique_ptr<Command> MakeEvalCommand() { return std::make_unique<EvalCommand>(); }
}  // namespace mapglue::cli
