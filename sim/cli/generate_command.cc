// `avmbench generate`: random scenarios from the scene vocabulary, reproducible
// from the seed, each with its `expect` bars.
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "sim/cli/commands.h"
#include "sim/scenario/generator.h"

namespace avm::sim {

void RegisterGenerateCommand(CLI::App& app) {
  struct Args {
    uint32_t seed = 1;
    int count = 10;
    std::string out, assets = "scenes/assets";
  };
  auto args = std::make_shared<Args>();
  auto* cmd = app.add_subcommand("generate", "Write random scenarios (ground, obstacles, rotation, speed, shadows, "
                                             "exposure mismatch, noise, bounce, a pad or not) with their expect bars");
  cmd->add_option("--seed", args->seed, "Seed: the same seed writes the same files")->required();
  cmd->add_option("--count", args->count, "How many")->required()->check(CLI::Range(1, 100000));
  cmd->add_option("--out", args->out, "Output folder")->required();
  cmd->add_option("--assets", args->assets, "The glTF assets folder (referenced relative to OUT)")->capture_default_str();
  cmd->callback([args] {
    namespace fs = std::filesystem;
    if (!fs::exists(fs::path(args->assets) / "cone.gltf")) {
      throw std::runtime_error("--assets " + args->assets + ": no cone.gltf there (run from the source tree or pass --assets)");
    }
    fs::create_directories(args->out);
    const std::string assets = fs::relative(fs::absolute(args->assets), fs::absolute(args->out)).generic_string();
    for (const GeneratedScenario& g : GenerateScenarios(args->seed, args->count, assets)) {
      const fs::path path = fs::path(args->out) / (g.name + ".json");
      std::ofstream file(path);
      if (!(file << g.json.dump(2) << "\n")) throw std::runtime_error(path.string() + ": cannot write");
      std::printf("%s  %s\n", path.string().c_str(), g.klass.c_str());
    }
  });
}

}  // namespace avm::sim
