// `avmbench render SCENARIO --out DIR`: frames, truth buffers and truth files.
#include <charconv>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "sim/cli/commands.h"
#include "sim/cli/progress.h"
#include "sim/render/camera_effects.h"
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
  double resolution_scale = 0;  // > 0: overrides the scenario's render.resolution_scale
  bool topview = false;
  bool contact_sheet = false;
};

void Write(const fs::path& path, const cv::Mat& image) {
  if (!cv::imwrite(path.string(), image)) throw std::runtime_error(path.string() + ": cannot write image");
}

// The four cameras (2 x 2, half size) beside the truth top view with objects,
// each labelled: realism at a glance.
cv::Mat ContactSheet(const std::array<cv::Mat, 4>& cameras, const cv::Mat& top) {
  const int cw = cameras[0].cols / 2, ch = cameras[0].rows / 2;
  const int side = 2 * ch;
  cv::Mat sheet(2 * ch, 2 * cw + side, CV_8UC3, cv::Scalar(0, 0, 0));
  auto label = [](cv::Mat tile, const std::string& text) {
    const double scale = std::max(0.4, tile.rows / 400.0 * 0.8);
    cv::putText(tile, text, {10, static_cast<int>(30 * scale)}, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(0, 0, 0), 4,
                cv::LINE_AA);
    cv::putText(tile, text, {10, static_cast<int>(30 * scale)}, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(255, 255, 255),
                1, cv::LINE_AA);
  };
  for (CameraId id : kAllCameras) {
    const int i = Index(id);
    cv::Mat tile = sheet(cv::Rect((i % 2) * cw, (i / 2) * ch, cw, ch));
    cv::resize(cameras[i], tile, tile.size(), 0, 0, cv::INTER_AREA);
    label(tile, CameraName(id));
  }
  cv::Mat tile = sheet(cv::Rect(2 * cw, 0, side, side));
  cv::resize(top, tile, tile.size(), 0, 0, cv::INTER_AREA);
  label(tile, "truth top view");
  return sheet;
}

void RunRender(const RenderArgs& args) {
  Scenario scenario = LoadScenario(args.scenario);
  if (args.resolution_scale > 0) scenario.SetResolutionScale(args.resolution_scale);
  const World world = BuildWorld(scenario);
  auto context = CreateOsMesaContext();
  Renderer renderer(*context, world, scenario.rig, scenario.lighting, RendererOptions::From(scenario.render));
  const CameraEffects effects(scenario.rig, scenario.camera_effects, scenario.seed);
  const fs::path out(args.out);
  fs::create_directories(out / "frames");
  SaveRig(scenario.rig, (out / "rig.yaml").string());
  std::ofstream truth_file(out / "truth.jsonl");
  std::ofstream tum_file(out / "trajectory_truth.tum");
  // The capture times, beside the frames: what `avmbench process` needs to run
  // the pipeline on them (not truth: a car's cameras stamp their frames).
  std::ofstream times_file(out / "frames" / "timestamps.txt");
  if (!truth_file || !tum_file || !times_file) throw std::runtime_error(args.out + ": cannot write truth files");
  times_file << "# frame folder, capture time [s]\n";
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
    std::array<cv::Mat, 4> colour;
    const std::array<CameraImages, 4> views = RenderSensorFrame(renderer, effects, scenario, f);
    for (CameraId id : kAllCameras) {
      const CameraImages& images = views[Index(id)];
      colour[Index(id)] = images.bgr;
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
    if (args.contact_sheet) {
      const cv::Mat sheet = ContactSheet(colour, renderer.RenderTopView(bev, world_from_vehicle, t, true).bgr);
      Write(dir / "contact_sheet.png", sheet);
      if (f == count - 1) Write(out / "contact_sheet.png", sheet);
    }
    truth_file << ToJson(MakeFrameTruth(scenario, world, f)).dump() << "\n";
    tum_file << TumLine(t, world_from_vehicle) << "\n";
    // The shortest text that reads back as the same double (0.1, not
    // 0.10000000000000001): `process` then gives the pipeline run's times.
    char stamp[64];
    const auto [end, ec] = std::to_chars(stamp, stamp + sizeof(stamp), t);
    times_file << name << ' ' << std::string(stamp, ec == std::errc() ? end : stamp) << "\n";
    bar.Update(f + 1);
  }
  std::printf("rendered %d frames of %s into %s/frames (with timestamps.txt; rig.yaml, truth.jsonl, trajectory_truth.tum beside)\n",
              count, scenario.name.c_str(), args.out.c_str());
}

}  // namespace

void RegisterRenderCommand(CLI::App& app) {
  auto args = std::make_shared<RenderArgs>();
  auto* cmd = app.add_subcommand("render", "Render a scenario's four fisheye views with truth buffers");
  cmd->add_option("scenario", args->scenario, "Scenario JSON file")->required();
  cmd->add_option("--out", args->out, "Output folder")->required();
  cmd->add_option("--frames", args->frames, "Render only the first N frames")->check(CLI::NonNegativeNumber);
  cmd->add_option("--resolution-scale", args->resolution_scale,
                  "Render the cameras at this scale of the rig's resolution (0.5: the CI size)")
      ->check(CLI::PositiveNumber);
  cmd->add_flag("--topview", args->topview, "Also write truth top views (ground only, ground + objects)");
  cmd->add_flag("--contact-sheet", args->contact_sheet,
                "Also write contact_sheet.png per frame (four cameras beside the truth top view); the last frame's "
                "also as OUT/contact_sheet.png");
  cmd->callback([args] { RunRender(*args); });
}

}  // namespace avm::sim
