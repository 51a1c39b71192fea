#pragma once
// The avmbench verbs.

#include <CLI/CLI.hpp>

namespace avm::sim {

void RegisterRenderCommand(CLI::App& app);
void RegisterAssetsCommand(CLI::App& app);
void RegisterProcessCommand(CLI::App& app);
void RegisterRunCommand(CLI::App& app);
void RegisterGenerateCommand(CLI::App& app);
void RegisterExperimentCommand(CLI::App& app);

}  // namespace avm::sim
