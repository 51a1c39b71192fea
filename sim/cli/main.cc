// avmbench: the AVM test bench's command line.
#include <cstdio>
#include <exception>

#include <CLI/CLI.hpp>

#include "sim/cli/commands.h"

int main(int argc, char** argv) {
  CLI::App app{"avmbench: closed-loop test bench for around-view-monitor software"};
  app.require_subcommand(1);
  avm::sim::RegisterRenderCommand(app);
  avm::sim::RegisterAssetsCommand(app);
  avm::sim::RegisterProcessCommand(app);
  avm::sim::RegisterRunCommand(app);
  avm::sim::RegisterGenerateCommand(app);
  avm::sim::RegisterExperimentCommand(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "avmbench: error: %s\n", e.what());
    return 2;
  }
  return 0;
}
