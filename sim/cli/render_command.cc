// `avmbench render SCENARIO --out DIR`: frames, truth buffers and truth files.
#include <cstdio>
#include <filesystem>
#include <fstream>

#include <opencv2/imgcodecs.hpp>

#include "sim/cli/commands.h"
#include "sim/cli/progress.h"
#include "sim/render/renderer.h"
#include "sim/scenario/scenario.h"
#include "sim/scene/world.h"
#include "sim/truth/frame_truth.h"

namespace avm::sim {
namespace {

namespace fs = std::filesystem;

struct RenderArgs {
  std::string scenario;
  std::string out;
  int frames = -1;
  bool topview = false;
};

void Write(const fs::path& path, const cv::Mat& image) {
  if (!cv::imwrite(path.string(), image)) throw std::runtime_error(path.string() + ": cannot write image");
}

void RunRender(const RenderArgs& args) {
  const Scenario scenario = LoadScenario(args.scenario);
  const World world = BuildWorld(scenario);
  auto context = CreateOsMesaContext();
  Renderer renderer(*context, world, scenario.rig, scenario.lighting, RendererOptions::From(scenario.render));
  const fs::path out(args.out);
  fs::create_directories(out / "frames");
  SaveRig(scenario.rig, (out / "rig.yaml").string());
  std::ofstream truth_file(out / "truth.jsonl");
  std::ofstream tum_file(out / "trajectory_truth.tum");
  if (!truth_file || !tum_file) throw std::runtime_error(args.out + ": cannot write truth files");
  tum_file << "# world_from_vehicle of " << scenario.name << ": t tx ty tz qx qy qz qw\n";
  const int count = args.frames >= 0 ? std::min(args.frames, scenario.FrameCount()) : scenario.FrameCount();
  const BevGeometry bev = DefaultBev(scenario.rig);
  ProgressBar bar("render " + scenario.name, count);
  for (int f = 0; f < count; ++f) {
    const double t = scenario.FrameTime(f);
    const Eigen::Isometry3d world_from_vehicle = scenario.WorldFromVehicleAt(t);
    char name[16];
    std::snprintf(name, sizeof(name), "%06d", f);
    const fs::path dir = out / "frames" / name;
    fs::create_directories(dir);
    for (CameraId id : kAllCameras) {
      const CameraImages images = renderer.RenderCamera(id, world_from_vehicle, t);
      const std::string cam = CameraName(id);
      Write(dir / (cam + ".png"), images.bgr);
      Write(dir / (cam + "_distance.tiff"), images.distance_m);
      Write(dir / (cam + "_id.png"), images.instance_id);
    }
    if (args.topview) {
      for (bool objects : {false, true}) {
        const TopView top = renderer.RenderTopView(bev, world_from_vehicle, t, objects);
        const std::string stem = objects ? "topview_objects" : "topview_ground";
        Write(dir / (stem + ".png"), top.bgr);
        Write(dir / (stem + "_id.png"), top.instance_id);
      }
    }
    truth_file << ToJson(MakeFrameTruth(scenario, world, f)).dump() << "\n";
    tum_file << TumLine(t, world_from_vehicle) << "\n";
    bar.Update(f + 1);
  }
  std::printf("rendered %d frames of %s into %s/frames (rig.yaml, truth.jsonl, trajectory_truth.tum beside)\n",
              count, scenario.name.c_str(), args.out.c_str());
}

}  // namespace

void RegisterRenderCommand(CLI::App& app) {
  auto args = std::make_shared<RenderArgs>();
  auto* cmd = app.add_subcommand("render", "Render a scenario's four fisheye views with truth buffers");
  cmd->add_option("scenario", args->scenario, "Scenario JSON file")->required();
  cmd->add_option("--out", args->out, "Output folder")->required();
  cmd->add_option("--frames", args->frames, "Render only the first N frames")->check(CLI::NonNegativeNumber);
  cmd->add_flag("--topview", args->topview, "Also write truth top views (ground only, ground + objects)");
  cmd->callback([args] { RunRender(*args); });
}

}  // namespace avm::sim
