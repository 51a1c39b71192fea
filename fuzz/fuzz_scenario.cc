// Fuzz target: the scenario loader (JSON). A clear error (an exception) is the
// right answer to bad input; a crash, a hang or undefined behaviour is a bug.
#include <exception>

#include "fuzz/fuzz_common.h"
#include "sim/scenario/scenario.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = avm::fuzz::WriteInput("scenario.json", data, size);
  try {
    const avm::sim::Scenario s = avm::sim::LoadScenario(path);
    // What a loaded scenario promises: a valid rig and a sane clip.
    s.rig.Check();
    if (s.FrameCount() > 0) (void)s.WorldFromVehicleAt(s.FrameTime(s.FrameCount() - 1));
  } catch (const std::exception&) {
  }
  return 0;
}
