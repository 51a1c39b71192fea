// `avmbench experiment table1|fig10|fig11`: the downward-view paper's design
// experiments on rendered clips, printed beside the paper's numbers.
#include <cstdio>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/stitcher.h"
#include "sim/cli/commands.h"
#include "sim/cli/progress.h"
#include "sim/experiments/motion_experiments.h"
#include "sim/render/camera_effects.h"
#include "sim/render/renderer.h"
#include "sim/scenario/scenario.h"
#include "sim/scene/world.h"

namespace avm::sim {
namespace {

namespace fs = std::filesystem;

struct ExperimentArgs {
  std::string name;
  std::vector<std::string> scenarios;
  int frames = -1;
  double resolution_scale = 0;
  std::string out;
  int trials = 50;
};

// Renders a scenario and stitches its BEVs as the pipeline would (same BEV
// geometry as `run`), keeping the grey BEV, its unknown mask and the truth.
BevClip RenderClip(const std::string& file, const ExperimentArgs& args) {
  Scenario scenario = LoadScenario(file);
  if (args.resolution_scale > 0) scenario.SetResolutionScale(args.resolution_scale);
  const World world = BuildWorld(scenario);
  auto context = CreateOsMesaContext();
  Renderer renderer(*context, world, scenario.rig, scenario.lighting, RendererOptions::From(scenario.render));
  const CameraEffects effects(scenario.rig, scenario.camera_effects, scenario.seed);
  BevClip clip;
  clip.name = scenario.name;
  clip.bev = DefaultBev(scenario.rig);
  clip.bev.m_per_px = 0.01 / std::min(1.0, scenario.render.resolution_scale);
  const BevStitcher stitcher(MakeBevRig(scenario.rig), clip.bev);
  const int count = args.frames >= 0 ? std::min(args.frames, scenario.FrameCount()) : scenario.FrameCount();
  ProgressBar bar("render " + scenario.name, count);
  Eigen::Isometry3d previous = Eigen::Isometry3d::Identity();
  std::array<cv::Vec3d, 4> gains;
  for (int f = 0; f < count; ++f) {
    const auto cams = RenderSensorFrame(renderer, effects, scenario, f);
    std::array<cv::Mat, 4> images;
    for (int c = 0; c < 4; ++c) images[c] = cams[c].bgr;
    BevFrame frame;
    stitcher.StitchInto(images, &frame, {true, true, true, true}, f > 0 ? &gains : nullptr);
    gains = frame.gains;
    cv::Mat grey;
    cv::cvtColor(frame.bgr, grey, cv::COLOR_BGR2GRAY);
    clip.grey.push_back(grey);
    clip.unknown.push_back(frame.unknown.clone());
    const Eigen::Isometry3d now = scenario.WorldFromVehicleAt(scenario.FrameTime(f));
    Motion2 step;
    if (f > 0) {
      const Pose6 p = ToPose6(previous.inverse() * now);
      step = {p.x_m, p.y_m, p.yaw_rad};
    }
    clip.truth_step.push_back(step);
    previous = now;
    bar.Update(f + 1);
  }
  return clip;
}

// The paper's Table I, datasets A (asphalt), B (brick), C (parking lot).
struct PaperRow {
  const char* detector;
  double detected[3], tracked[3];
};
constexpr PaperRow kPaperTable1[] = {
    {"Harris", {31.45, 14.85, 90.7}, {2.18, 1.25, 12.45}},
    {"SIFT", {42.82, 7.23, 97.95}, {1.65, 1.37, 6.72}},
    {"ORB", {27.47, 5.45, 73.21}, {11.14, 1.50, 31.26}},
    {"Shi-Tomasi", {96.11, 87.45, 100}, {17.49, 8.15, 21.89}},
};

nlohmann::json Table1(const std::vector<BevClip>& clips, const EgoMotionOptions& options) {
  nlohmann::json out = nlohmann::json::array();
  std::printf("\nTable I: features detected per detection (up to %d per ROI) and frames tracked (KLT, new set at <= 10)\n",
              options.max_corners);
  std::printf("paper datasets: A asphalt, B brick, C parking lot; ours in the order given\n");
  std::printf("%-12s %-28s %9s %9s %9s %10s   %s\n", "detector", "scenario", "detected", "tracked", "correct", "features",
              "paper detected / tracked");
  for (size_t s = 0; s < clips.size(); ++s) {
    for (const DetectorRow& r : RunTable1(clips[s], options)) {
      char paper[64] = "-";
      for (const PaperRow& p : kPaperTable1) {
        if (r.detector == p.detector && s < 3) std::snprintf(paper, sizeof paper, "%c: %.2f / %.2f", 'A' + static_cast<int>(s), p.detected[s], p.tracked[s]);
      }
      std::printf("%-12s %-28s %9.2f %9.2f %9.2f %10d   %s\n", r.detector.c_str(), clips[s].name.c_str(), r.detected_per_detection,
                  r.frames_tracked, r.frames_tracked_correctly, r.features, paper);
      out.push_back({{"scenario", clips[s].name}, {"detector", r.detector}, {"detected_per_detection", r.detected_per_detection},
                     {"frames_tracked", r.frames_tracked}, {"frames_tracked_correctly", r.frames_tracked_correctly},
                     {"features", r.features}, {"detections", r.detections}});
    }
  }
  std::printf("(tracked: KLT steps until lost or out of the ROI; correct: steps until the track is > 1 px from truth)\n");
  return out;
}

nlohmann::json Fig10(const std::vector<BevClip>& clips, const EgoMotionOptions& options) {
  nlohmann::json out = nlohmann::json::array();
  std::printf("\nFig. 10: forward-backward errors (>= %.1f px) detected over k frames, share of those at k = 10\n",
              options.fb_max_error_px);
  std::printf("paper: more than 50 %% at k = 3; 100 %% at k = 10 by definition\n");
  for (const BevClip& clip : clips) {
    const FbExperiment e = RunFig10(clip, options, 10);
    std::printf("%s: %d tracks with 10 frames of history, %d truly wrong (> 2 px from truth)\n", clip.name.c_str(), e.tracks, e.wrong);
    std::printf("%4s %9s %10s %14s %14s %10s\n", "k", "flagged", "share [%]", "wrong caught", "right dropped", "ms/frame");
    nlohmann::json rows = nlohmann::json::array();
    for (const FbRow& r : e.rows) {
      std::printf("%4d %9d %10.1f %8d (%3.0f%%) %14d %10.2f\n", r.k, r.flagged, 100 * r.share_of_max_k, r.wrong_caught,
                  e.wrong > 0 ? 100.0 * r.wrong_caught / e.wrong : 0.0, r.right_dropped, r.ms_per_frame);
      rows.push_back({{"k", r.k}, {"flagged", r.flagged}, {"share_of_k10", r.share_of_max_k}, {"wrong_caught", r.wrong_caught},
                      {"right_dropped", r.right_dropped}, {"ms_per_frame", r.ms_per_frame}});
    }
    out.push_back({{"scenario", clip.name}, {"tracks", e.tracks}, {"wrong", e.wrong}, {"rows", rows}});
  }
  return out;
}

nlohmann::json Fig11(const std::vector<BevClip>& clips, const EgoMotionOptions& options, int trials) {
  nlohmann::json out = nlohmann::json::array();
  const std::vector<int> iterations = {1, 2, 3, 4, 5, 7, 10, 15, 20, 30, 40, 50};
  std::printf("\nFig. 11: RANSAC iterations against the best inlier count (share of the count at 50), %d trials a frame\n", trials);
  std::printf("paper: more than 90 %% at 10 iterations; input: plain KLT pairs that pass the %d-frame forward-backward check\n",
              options.fb_frames);
  for (const BevClip& clip : clips) {
    std::printf("%s\n%10s %14s %16s %16s %18s\n", clip.name.c_str(), "iterations", "of 50 [%]", "of truth [%]",
                "motion RMS [mm]", "motion median [mm]");
    nlohmann::json rows = nlohmann::json::array();
    for (const RansacRow& r : RunFig11(clip, options, iterations, trials)) {
      std::printf("%10d %14.1f %16.1f %16.2f %18.2f\n", r.iterations, 100 * r.share_of_max, 100 * r.share_of_truth,
                  r.trans_rms_mm, r.trans_median_mm);
      rows.push_back({{"iterations", r.iterations}, {"share_of_50", r.share_of_max}, {"share_of_truth", r.share_of_truth},
                      {"trans_rms_mm", r.trans_rms_mm}, {"trans_median_mm", r.trans_median_mm}, {"frames", r.frames}});
    }
    out.push_back({{"scenario", clip.name}, {"rows", rows}});
  }
  return out;
}

}  // namespace

void RegisterExperimentCommand(CLI::App& app) {
  auto args = std::make_shared<ExperimentArgs>();
  auto* cmd = app.add_subcommand("experiment", "The downward-view paper's experiments (Table I, Fig. 10, Fig. 11) on rendered clips");
  cmd->add_option("name", args->name, "table1, fig10, fig11, or all (the three on the same clips)")
      ->required()
      ->check(CLI::IsMember({"table1", "fig10", "fig11", "all"}));
  cmd->add_option("scenarios", args->scenarios, "Scenario files (for table1: asphalt, brick, parking lot, as the paper's A, B, C)")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--frames", args->frames, "At most this many frames of each scenario");
  cmd->add_option("--resolution-scale", args->resolution_scale, "Camera resolution scale (0.5: CI size)")->check(CLI::Range(0.05, 4.0));
  cmd->add_option("--trials", args->trials, "fig11: random RANSAC runs per frame")->check(CLI::Range(1, 10000))->capture_default_str();
  cmd->add_option("--out", args->out, "Also write the table as JSON to this file");
  cmd->callback([args] {
    std::vector<BevClip> clips;
    for (const std::string& file : args->scenarios) clips.push_back(RenderClip(file, *args));
    // Plain KLT with OpenCV's default 21 px window: the paper's design questions
    // asked of a textbook tracker (the pipeline narrows its window to 15 px for speed).
    EgoMotionOptions options;
    options.klt_window_px = 21;
    nlohmann::json result = nlohmann::json::object();
    const bool all = args->name == "all";
    if (all || args->name == "table1") result["table1"] = Table1(clips, options);
    if (all || args->name == "fig10") result["fig10"] = Fig10(clips, options);
    if (all || args->name == "fig11") result["fig11"] = Fig11(clips, options, args->trials);
    if (!args->out.empty()) {
      std::ofstream file(args->out);
      if (!(file << result.dump(2) << "\n")) {
        throw std::runtime_error(args->out + ": cannot write");
      }
    }
  });
}

}  // namespace avm::sim
