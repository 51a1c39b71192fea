#pragma once
// Random scenarios drawn from the scene vocabulary (`avmbench generate`): each
// is valid scenario JSON with its `expect` bars, and the same seed gives the
// same files on any machine.

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace avm::sim {

struct GeneratedScenario {
  std::string name;   // gen_<seed>_<index>
  std::string klass;  // what was drawn, e.g. "brick tight_turn both_sides pad shadows exposure bounce"
  nlohmann::json json;
};

// `count` scenarios from `seed`; asset paths are written relative to the folder
// the files will live in (`assets_from_out`: the assets folder as seen from there).
std::vector<GeneratedScenario> GenerateScenarios(uint32_t seed, int count, const std::string& assets_from_out);

}  // namespace avm::sim
