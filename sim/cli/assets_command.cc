// `avmbench make-assets`: writes the project's generated glTF assets.
#include <cstdio>
#include <filesystem>

#include "sim/cli/commands.h"
#include "sim/scene/gltf_io.h"
#include "sim/scene/primitives.h"

namespace avm::sim {

void RegisterAssetsCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("make-assets", "Write the generated glTF assets (cone, ...) into a folder");
  auto out = std::make_shared<std::string>("scenes/assets");
  cmd->add_option("--out", *out, "Output folder")->capture_default_str();
  cmd->callback([out] {
    std::filesystem::create_directories(*out);
    const std::string cone = (std::filesystem::path(*out) / "cone.gltf").string();
    SaveGltfModel(MakeConeModel(), cone);
    std::printf("wrote %s\n", cone.c_str());
  });
}

}  // namespace avm::sim
