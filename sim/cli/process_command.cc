// `avmbench process`: the core alone on recorded frames (renders or a real rig).
#include <cstdio>
#include <filesystem>
#include <regex>

#include <opencv2/imgcodecs.hpp>

#include "core/birdseye/stitcher.h"
#include "core/io/image_input.h"
#include "sim/cli/commands.h"
#include "sim/cli/progress.h"

namespace avm::sim {
namespace {

namespace fs = std::filesystem;

struct ProcessArgs {
  std::string rig, frames, out, bev, blend = "weighted";
  bool no_equalize = false;
};

// "1000x1000@0.01" -> a BEV of that many pixels centred where the rig's default is.
BevGeometry ParseBev(const std::string& text, const BevGeometry& fallback) {
  if (text.empty()) return fallback;
  const std::regex pattern(R"((\d+)x(\d+)@([0-9.eE+-]+))");
  std::smatch m;
  if (!std::regex_match(text, m, pattern)) {
    throw std::invalid_argument("--bev " + text + ": expected WxH@M_PER_PX, e.g. 1000x1000@0.01");
  }
  const int w = std::stoi(m[1]), h = std::stoi(m[2]);
  const double mpp = std::stod(m[3]);
  const double cx = 0.5 * (fallback.x_min_m + fallback.x_max_m), cy = 0.5 * (fallback.y_min_m + fallback.y_max_m);
  BevGeometry g;
  g.m_per_px = mpp;
  g.x_min_m = cx - 0.5 * h * mpp;
  g.x_max_m = cx + 0.5 * h * mpp;
  g.y_min_m = cy - 0.5 * w * mpp;
  g.y_max_m = cy + 0.5 * w * mpp;
  try {
    g.Check();
  } catch (const std::exception& e) {
    throw std::invalid_argument("--bev " + text + ": " + e.what());
  }
  return g;
}

cv::Mat ReadCameraImage(const fs::path& dir, CameraId id) {
  std::vector<std::string> names = {std::string(CameraName(id)) + ".png"};
  if (id == CameraId::kRear) names.push_back("back.png");
  for (const std::string& name : names) {
    const fs::path path = dir / name;
    if (!fs::exists(path)) continue;
    cv::Mat image = ReadCameraImageFile(path.string());
    return image;
  }
  throw std::runtime_error(dir.string() + ": no " + names[0] + (names.size() > 1 ? " or back.png" : ""));
}

void RunProcess(const ProcessArgs& args) {
  const BevRig rig = IsSurroundViewRigFolder(args.rig) ? LoadSurroundViewRig(args.rig) : MakeBevRig(LoadRig(args.rig));
  StitchOptions options;
  if (args.blend == "narrow") options.blend = SeamBlend::kNarrow;
  else if (args.blend != "weighted") throw std::invalid_argument("--blend " + args.blend + ": expected weighted or narrow");
  options.equalize = !args.no_equalize;
  const BevStitcher stitcher(rig, ParseBev(args.bev, rig.default_bev), options);
  // Numbered frame folders, or the four images in the folder itself.
  std::vector<fs::path> frames;
  if (!fs::is_directory(args.frames)) throw std::runtime_error(args.frames + ": not a folder");
  for (const auto& entry : fs::directory_iterator(args.frames)) {
    if (entry.is_directory() && std::regex_match(entry.path().filename().string(), std::regex(R"(\d+)"))) {
      frames.push_back(entry.path());
    }
  }
  std::sort(frames.begin(), frames.end());
  if (frames.empty()) frames.push_back(args.frames);
  fs::create_directories(fs::path(args.out) / "bev");
  ProgressBar bar("process", static_cast<int>(frames.size()));
  BevFrame bev;
  for (size_t i = 0; i < frames.size(); ++i) {
    std::array<cv::Mat, 4> images;
    for (CameraId id : kAllCameras) images[Index(id)] = ReadCameraImage(frames[i], id);
    try {
      stitcher.StitchInto(images, &bev);
    } catch (const std::invalid_argument& e) {
      throw std::runtime_error(frames[i].string() + ": " + e.what());
    }
    char name[32];
    std::snprintf(name, sizeof(name), "%06zu.png", i);
    const fs::path path = fs::path(args.out) / "bev" / name;
    if (!cv::imwrite(path.string(), bev.bgr)) throw std::runtime_error(path.string() + ": cannot write");
    bar.Update(static_cast<int>(i + 1));
  }
  std::printf("wrote %zu BEV frames (%dx%d at %.3f m/px) into %s/bev\n", frames.size(), stitcher.geometry().width_px(),
              stitcher.geometry().height_px(), stitcher.geometry().m_per_px, args.out.c_str());
}

}  // namespace

void RegisterProcessCommand(CLI::App& app) {
  auto args = std::make_shared<ProcessArgs>();
  auto* cmd = app.add_subcommand("process", "Run the core on recorded frames and write bird's-eye views");
  cmd->add_option("--rig", args->rig, "rig.yaml, or a folder of surround-view yaml files")->required();
  cmd->add_option("--frames", args->frames, "Folder of numbered frame folders, or of the four images")->required();
  cmd->add_option("--out", args->out, "Output folder")->required();
  cmd->add_option("--bev", args->bev, "BEV size and resolution WxH@M_PER_PX (default: the rig's)");
  cmd->add_option("--blend", args->blend, "Seam blending: weighted or narrow")->capture_default_str();
  cmd->add_flag("--no-equalize", args->no_equalize, "Do not equalise exposure between cameras");
  cmd->callback([args] { RunProcess(*args); });
}

}  // namespace avm::sim
