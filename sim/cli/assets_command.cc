// `avmbench make-assets`: writes the project's generated glTF assets.
#include <cstdio>
#include <filesystem>

#include <fstream>

#include "sim/cli/commands.h"

#include "core/camera/rig.h"
#include "sim/scenario/calibration_scene.h"
#include "sim/scene/gltf_io.h"
#include "sim/scene/assets.h"

namespace avm::sim {

void RegisterAssetsCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("make-assets", "Write the generated glTF assets (cone, charging pad, car, ...) into a folder");
  auto out = std::make_shared<std::string>("scenes/assets");
  cmd->add_option("--out", *out, "Output folder")->capture_default_str();
  cmd->callback([out] {
    std::filesystem::create_directories(*out);
    for (const GeneratedAsset& asset : GeneratedAssets()) {
      const std::string path = (std::filesystem::path(*out) / asset.file).string();
      SaveGltfModel(asset.make(), path);
      std::printf("wrote %s\n", path.c_str());
    }
  });

  auto* cal = app.add_subcommand("make-calibration",
                                 "Write a calibration scenario: a chessboard across each camera's field of view");
  auto rig = std::make_shared<std::string>("default");
  auto cal_out = std::make_shared<std::string>("scenes/calibration_checkerboard.json");
  cal->add_option("--rig", *rig, "\"default\" or a rig.yaml path (written into the scenario as given)")->capture_default_str();
  cal->add_option("--out", *cal_out, "Scenario file to write")->capture_default_str();
  cal->callback([rig, cal_out] {
    const Rig r = *rig == "default" ? DefaultRig() : LoadRig(*rig);
    const nlohmann::json scenario = MakeCalibrationScenario(r, *rig, CalibrationSceneOptions{});
    std::ofstream file(*cal_out);
    if (!file) throw std::runtime_error(*cal_out + ": cannot write");
    file << scenario.dump(2) << "\n";
    std::printf("wrote %s\n", cal_out->c_str());
  });
}

}  // namespace avm::sim
