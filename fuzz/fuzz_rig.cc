// Fuzz target: both rig formats. The input is our rig.yaml; the same bytes are
// also the front camera of a surround-view rig folder whose other three files
// are the real sample's.
#include <exception>
#include <filesystem>

#include "core/birdseye/ground_projector.h"
#include "core/camera/rig.h"
#include "fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace fs = std::filesystem;
  const std::string rig_path = avm::fuzz::WriteInput("rig.yaml", data, size);
  try {
    const avm::Rig rig = avm::LoadRig(rig_path);
    rig.Check();
    const avm::BevRig bev = avm::MakeBevRig(rig);
    for (const auto& cam : bev.cameras) (void)cam->PixelOfGround(Eigen::Vector2d(4.0, 1.0));
  } catch (const std::exception&) {
  }
  static const fs::path folder = [] {
    const fs::path f = avm::fuzz::Scratch() / "surround";
    fs::create_directories(f);
    for (const char* name : {"back.yaml", "left.yaml", "right.yaml"}) {
      fs::copy_file(fs::path(AVM_SHARED_DIR) / "real/surround-view-sample" / name, f / name, fs::copy_options::overwrite_existing);
    }
    return f;
  }();
  avm::fuzz::WriteInput("surround/front.yaml", data, size);
  try {
    const avm::BevRig bev = avm::LoadSurroundViewRig(folder.string());
    for (const auto& cam : bev.cameras) (void)cam->PixelOfGround(Eigen::Vector2d(2.0, 0.5));
  } catch (const std::exception&) {
  }
  return 0;
}
