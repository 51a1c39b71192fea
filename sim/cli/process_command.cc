// `avmbench process`: the core alone on recorded frames (renders or a real rig).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <regex>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/birdseye/stitcher.h"
#include "core/io/image_input.h"
#include "core/pipeline/pipeline.h"
#include "sim/cli/commands.h"
#include "sim/cli/progress.h"
#include "sim/cli/result_json.h"
#include "sim/eval/overlay.h"
#include "sim/truth/frame_truth.h"

namespace avm::sim {
namespace {

namespace fs = std::filesystem;

struct ProcessArgs {
  std::string rig, frames, out, bev, blend = "weighted";
  bool no_equalize = false;
  bool no_calibration_refinement = false;
  bool motion_attitude = false;
  bool no_motion_attitude = false;
  double fps = 0;           // > 0: frames captured at this rate (without timestamps.txt)
  bool stitch_only = false;  // the bird's-eye view alone, no other stage
  bool overlay = false;      // also OUT/overlay/: what the stages said, drawn on the BEV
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

// Capture times of the frame folders, in their order: from DIR/timestamps.txt
// when there is one (a line "NAME T_S" per folder, as `avmbench render` writes
// it; # starts a comment), else one frame every 1 / fps seconds from 0, else
// (a single frame) 0. Anything else is an error naming the file and line.
std::vector<double> FrameTimes(const fs::path& dir, const std::vector<fs::path>& frames, double fps) {
  const fs::path file = dir / "timestamps.txt";
  std::vector<double> times;
  if (fs::exists(file)) {
    if (fps > 0) throw std::runtime_error(file.string() + " gives the capture times: --fps too is one source too many");
    std::ifstream in(file);
    if (!in) throw std::runtime_error(file.string() + ": cannot read");
    struct Stamp {
      double t_s;
      int line;
    };
    std::map<std::string, Stamp> by_name;
    std::string line;
    for (int number = 1; std::getline(in, line); ++number) {
      const size_t hash = line.find('#');
      if (hash != std::string::npos) line.erase(hash);
      std::istringstream fields(line);
      std::string name, value, extra;
      if (!(fields >> name)) continue;
      const std::string where = file.string() + " line " + std::to_string(number) + ": ";
      if (!(fields >> value) || (fields >> extra)) throw std::runtime_error(where + "expected \"FOLDER T_S\", got \"" + line + "\"");
      double t = 0;
      try {
        size_t used = 0;
        t = std::stod(value, &used);
        if (used != value.size()) throw std::invalid_argument(value);
      } catch (const std::out_of_range&) {
        throw std::runtime_error(where + "time \"" + value + "\" is out of range");
      } catch (const std::exception&) {
        throw std::runtime_error(where + "time \"" + value + "\" is not a number");
      }
      if (!std::isfinite(t)) throw std::runtime_error(where + "time " + value + " is not finite");
      if (!by_name.emplace(name, Stamp{t, number}).second) throw std::runtime_error(where + "folder " + name + " listed twice");
    }
    int last_line = 0;
    for (const fs::path& frame : frames) {
      const std::string name = frame.filename().string();
      const auto it = by_name.find(name);
      if (it == by_name.end()) throw std::runtime_error(file.string() + ": no line for frame folder " + name);
      if (!times.empty() && !(it->second.t_s > times.back())) {
        throw std::runtime_error(file.string() + " line " + std::to_string(it->second.line) + ": frame folder " + name +
                                 " at " + std::to_string(it->second.t_s) + " s does not follow the folder before it (line " +
                                 std::to_string(last_line) + ", " + std::to_string(times.back()) + " s)");
      }
      times.push_back(it->second.t_s);
      last_line = it->second.line;
    }
    return times;
  }
  if (fps > 0) {
    for (size_t i = 0; i < frames.size(); ++i) times.push_back(static_cast<double>(i) / fps);
    return times;
  }
  if (frames.size() > 1) {
    throw std::runtime_error(dir.string() + ": " + std::to_string(frames.size()) +
                             " frames and no timestamps.txt: give --fps (the pipeline needs their capture times)");
  }
  return {0.0};
}

// The frame's BEV with what the stages said drawn on it: the near-obstacle
// corners (sim/eval/overlay.h), the pad found (green) and the receiver coil
// (yellow cross), and a line of text: the time, the motion's and the pad's
// status.
cv::Mat Overlay(const FrameResult& result, const Pipeline& pipeline, const BevRig& rig) {
  cv::Mat image = result.bev.frame.bgr.clone();
  const BevGeometry& bev = pipeline.stitcher().geometry();
  DrawObstacles(image, bev, pipeline.obstacle_detector(), result.obstacles, rig);
  if (result.pad.status != StageStatus::kUnavailable) {
    DrawPadOutline(image, bev, result.pad.centre_m, result.pad.yaw_rad, cv::Scalar(0, 255, 0));
  }
  if (rig.receiver_coil_m) {
    const Eigen::Vector2d c = bev.PixelFromVehicle(*rig.receiver_coil_m);
    cv::drawMarker(image, cv::Point(cvRound(c.x()), cvRound(c.y())), cv::Scalar(0, 255, 255), cv::MARKER_CROSS, 12, 1);
  }
  char text[256];
  std::snprintf(text, sizeof(text), "%.2f s  motion %s  pad %s", result.t_s, StatusName(result.motion.status),
                result.pad.status != StageStatus::kUnavailable ? result.pad.guidance.c_str() : result.pad.reason.c_str());
  const double scale = std::max(0.4, image.rows / 1000.0 * 0.6);
  const cv::Point at(8, static_cast<int>(24 * scale));
  cv::putText(image, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
  cv::putText(image, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  return image;
}

// Four videos, one a camera (CAM.mp4, .mkv, .avi or .mov; the rear one also
// back.*), read in step: the recordings of a real rig. Empty when DIR has none.
class VideoSource {
 public:
  // `timed`: the frames' capture times are wanted (the pipeline needs them).
  VideoSource(const fs::path& dir, double fps, bool timed) : fps_(fps), timed_(timed) {
    for (CameraId id : kAllCameras) {
      std::vector<std::string> stems = {CameraName(id)};
      if (id == CameraId::kRear) stems.push_back("back");
      for (const std::string& stem : stems) {
        for (const char* ext : {".mp4", ".mkv", ".avi", ".mov"}) {
          if (paths_[Index(id)].empty() && fs::exists(dir / (stem + ext))) paths_[Index(id)] = dir / (stem + ext);
        }
      }
    }
    int found = 0;
    for (const fs::path& p : paths_) found += !p.empty();
    if (found == 0) return;
    for (CameraId id : kAllCameras) {
      const fs::path& path = paths_[Index(id)];
      if (path.empty()) throw std::runtime_error(dir.string() + ": videos of some cameras but none of the " + CameraName(id) + " camera");
      if (!captures_[Index(id)].open(path.string()) || !captures_[Index(id)].isOpened()) {
        throw std::runtime_error(path.string() + ": cannot open the video");
      }
    }
  }
  bool empty() const { return paths_[0].empty(); }
  int count() const { return static_cast<int>(captures_[0].get(cv::CAP_PROP_FRAME_COUNT)); }
  // The next frame of every camera and its capture time; false at the end of
  // the shortest video (named on stderr when the others go on).
  bool Next(std::array<cv::Mat, 4>& images, double& t_s) {
    std::array<bool, 4> read{};
    for (CameraId id : kAllCameras) {
      read[Index(id)] = captures_[Index(id)].read(images[Index(id)]) && !images[Index(id)].empty();
    }
    if (std::find(read.begin(), read.end(), false) != read.end()) {
      if (std::find(read.begin(), read.end(), true) != read.end()) {
        for (CameraId id : kAllCameras) {
          if (read[Index(id)]) continue;
          std::fprintf(stderr, "process: %s ends after %d frames, before another camera's video; stopped there\n",
                       paths_[Index(id)].string().c_str(), frame_);
        }
      }
      return false;
    }
    if (fps_ > 0) {
      t_s = frame_ / fps_;
    } else if (!timed_) {
      t_s = 0;
    } else {
      // Each video's own time, to the microsecond (the container's times come
      // through the library's floating point: 700.0000000000001 ms for frame 7
      // at 10 Hz). The four must agree within half a frame.
      std::array<double, 4> t{};
      for (CameraId id : kAllCameras) {
        t[Index(id)] = std::round(captures_[Index(id)].get(cv::CAP_PROP_POS_MSEC) * 1000.0) / 1e6;
      }
      t_s = t[0];
      if (!std::isfinite(t_s) || (frame_ > 0 && !(t_s > last_t_s_))) {
        throw std::runtime_error(paths_[0].string() + ": frame " + std::to_string(frame_) +
                                 " has no usable timestamp (" + std::to_string(t_s) + " s): give --fps");
      }
      const double half_frame = frame_ > 0 ? 0.5 * (t_s - last_t_s_) : 0.0;
      for (CameraId id : kAllCameras) {
        if (frame_ > 0 && !(std::abs(t[Index(id)] - t_s) <= half_frame)) {
          throw std::runtime_error(paths_[Index(id)].string() + ": frame " + std::to_string(frame_) + " at " +
                                   std::to_string(t[Index(id)]) + " s, the " + paths_[0].filename().string() +
                                   " frame at " + std::to_string(t_s) + " s: the videos are not in step");
        }
      }
    }
    last_t_s_ = t_s;
    ++frame_;
    return true;
  }

 private:
  double fps_;
  bool timed_;
  std::array<fs::path, 4> paths_;
  std::array<cv::VideoCapture, 4> captures_;
  int frame_ = 0;
  double last_t_s_ = 0;
};

void RunProcess(const ProcessArgs& args) {
  std::vector<std::string> notes;
  const bool surround_view = IsSurroundViewRigFolder(args.rig);
  const BevRig rig = surround_view ? LoadSurroundViewRig(args.rig, &notes) : MakeBevRig(LoadRig(args.rig));
  for (const std::string& note : notes) std::fprintf(stderr, "process: %s\n", note.c_str());
  if (surround_view) {
    // Where the homographies put the cameras: a check of the calibration a
    // person can read (the vehicle frame at the car rectangle's centre).
    std::string where;
    for (CameraId id : kAllCameras) {
      const auto c = rig.cameras[Index(id)]->Centre();
      char text[96];
      if (c) {
        std::snprintf(text, sizeof text, "%s (%.2f, %.2f, %.2f)", CameraName(id), c->x(), c->y(), c->z());
      } else {
        std::snprintf(text, sizeof text, "%s (ground only)", CameraName(id));
      }
      where += (where.empty() ? "" : ", ") + std::string(text);
    }
    std::fprintf(stderr, "process: camera centres from the homographies [m, x forward, y left, z up]: %s\n", where.c_str());
  }
  PipelineOptions options;
  if (args.blend == "narrow") options.stitch.blend = SeamBlend::kNarrow;
  else if (args.blend != "weighted") throw std::invalid_argument("--blend " + args.blend + ": expected weighted or narrow");
  options.stitch.equalize = !args.no_equalize;
  options.refine_calibration = !args.no_calibration_refinement;
  if (args.motion_attitude) options.motion.attitude_terms = AttitudeTerms::kOn;
  if (args.no_motion_attitude) options.motion.attitude_terms = AttitudeTerms::kOff;
  const BevGeometry geometry = ParseBev(args.bev, rig.default_bev);
  if (args.stitch_only && args.overlay) {
    throw std::invalid_argument("--overlay draws what the stages said, and --stitch-only runs none of them");
  }
  // Numbered frame folders, four videos, or the four images in the folder itself.
  if (!fs::is_directory(args.frames)) throw std::runtime_error(args.frames + ": not a folder");
  std::vector<fs::path> frames;
  const std::regex number(R"(\d+)");
  for (const auto& entry : fs::directory_iterator(args.frames)) {
    if (entry.is_directory() && std::regex_match(entry.path().filename().string(), number)) frames.push_back(entry.path());
  }
  // In the order of their numbers (9 before 10), not of their names.
  auto value = [](const fs::path& p) {
    const std::string name = p.filename().string();
    const size_t first = std::min(name.find_first_not_of('0'), name.size());
    return std::pair<size_t, std::string>(name.size() - first, name.substr(first));
  };
  std::sort(frames.begin(), frames.end(), [&](const fs::path& a, const fs::path& b) {
    const auto va = value(a), vb = value(b);
    return va != vb ? va < vb : a.filename() < b.filename();
  });
  const bool numbered = !frames.empty();
  const bool timed = !args.stitch_only;  // the stitch alone needs no capture times
  std::optional<VideoSource> videos;
  if (frames.empty()) {
    videos.emplace(args.frames, args.fps, timed);
    if (videos->empty()) videos.reset();
  }
  if (frames.empty() && !videos) {  // the four images
    if (!fs::exists(fs::path(args.frames) / "front.png")) {
      throw std::runtime_error(args.frames + ": no numbered frame folders, no camera videos (front.mp4, ...) and no "
                               "camera images (front.png, ...)");
    }
    frames.push_back(args.frames);
  }
  const std::vector<double> times =
      numbered && timed ? FrameTimes(args.frames, frames, args.fps) : std::vector<double>(frames.size(), 0.0);
  // Frame i: its images and time, false past the last one; `where` names it in errors.
  std::string where;
  auto next = [&](size_t i, std::array<cv::Mat, 4>& images, double& t_s) {
    if (videos) {
      where = args.frames + " frame " + std::to_string(i);
      return videos->Next(images, t_s);
    }
    if (i >= frames.size()) return false;
    where = frames[i].string();
    for (CameraId id : kAllCameras) images[Index(id)] = ReadCameraImage(frames[i], id);
    t_s = times[i];
    return true;
  };
  const fs::path out(args.out);
  fs::create_directories(out / "bev");
  std::optional<BevStitcher> stitcher;
  std::optional<Pipeline> pipeline;
  std::ofstream results, trajectory;
  if (args.stitch_only) {
    stitcher.emplace(rig, geometry, options.stitch);
  } else {
    pipeline.emplace(rig, geometry, options);
    if (args.overlay) fs::create_directories(out / "overlay");
    results.open(out / "results.jsonl");
    trajectory.open(out / "trajectory_estimate.tum");
    if (!results || !trajectory) throw std::runtime_error(args.out + ": cannot write results.jsonl or trajectory_estimate.tum");
    trajectory << "# integrated ego-motion from the first frame: t tx ty tz qx qy qz qw\n";
  }
  ProgressBar bar("process", videos ? std::max(1, videos->count()) : static_cast<int>(frames.size()));
  BevFrame bev;
  auto write = [&](size_t i, const cv::Mat& image, const char* folder = "bev") {
    char name[32];
    std::snprintf(name, sizeof(name), "%06zu.png", i);
    const fs::path path = out / folder / name;
    if (!cv::imwrite(path.string(), image)) throw std::runtime_error(path.string() + ": cannot write");
  };
  size_t done = 0;
  std::array<cv::Mat, 4> images;
  double t_s = 0;
  for (; next(done, images, t_s); ++done) {
    try {
      if (stitcher) {
        stitcher->StitchInto(images, &bev);
        write(done, bev.bgr);
      } else {
        FrameInput input;
        input.t_s = t_s;
        input.images = images;
        const FrameResult result = pipeline->Process(input);
        write(done, result.bev.frame.bgr);  // the under-vehicle view fills the car's footprint
        results << ResultJson(static_cast<int>(done), t_s, result).dump() << "\n";
        if (args.overlay) write(done, Overlay(result, *pipeline, rig), "overlay");
        trajectory << TumLine(t_s, result.odometry_from_vehicle) << "\n";
      }
    } catch (const std::invalid_argument& e) {
      throw std::runtime_error(where + ": " + e.what());
    }
    bar.Update(static_cast<int>(done + 1));
  }
  if (done == 0) throw std::runtime_error(args.frames + ": no frame to process");
  if (results.is_open() && !(results.flush() && trajectory.flush())) {
    throw std::runtime_error(args.out + ": writing results.jsonl or trajectory_estimate.tum failed");
  }
  const BevGeometry& g = stitcher ? stitcher->geometry() : pipeline->stitcher().geometry();
  std::printf("wrote %zu BEV frames (%dx%d at %.3f m/px) into %s/bev%s\n", done, g.width_px(), g.height_px(),
              g.m_per_px, args.out.c_str(),
              stitcher ? "" : " (the ground under the car from the under-vehicle view, black until seen); results.jsonl and trajectory_estimate.tum beside");
}

}  // namespace

void RegisterProcessCommand(CLI::App& app) {
  auto args = std::make_shared<ProcessArgs>();
  auto* cmd = app.add_subcommand("process", "Run the core pipeline on recorded frames: bird's-eye views and every stage's results");
  cmd->add_option("--rig", args->rig, "rig.yaml, or a folder of surround-view yaml files")->required();
  cmd->add_option("--frames", args->frames,
                  "Folder of numbered frame folders, of the four images, or of four videos (CAM.mp4, .mkv, .avi, .mov)")
      ->required();
  cmd->add_option("--out", args->out, "Output folder")->required();
  cmd->add_option("--bev", args->bev, "BEV size and resolution WxH@M_PER_PX (default: the rig's)");
  cmd->add_option("--blend", args->blend, "Seam blending: weighted or narrow")->capture_default_str();
  cmd->add_flag("--no-equalize", args->no_equalize, "Do not equalise exposure between cameras");
  cmd->add_flag("--no-calibration-refinement", args->no_calibration_refinement,
               "Keep the calibration as given: no online refinement of the cameras' yaw, nor of the body's attitude, from the overlaps");
  cmd->add_option("--fps", args->fps, "Frame rate of the recording, where its folder has no timestamps.txt (videos: instead of their own times)")
      ->check(CLI::PositiveNumber);
  cmd->add_flag("--motion-attitude", args->motion_attitude,
               "Ego-motion: solve for the body's change of pitch, roll and height in every frame (priors 0.5 degrees and "
               "1 cm a frame), not only while the body is found rocking on its springs (the default; either needs the "
               "cameras' centres: our rig file, or homographies that give them)")
      ->excludes(cmd->add_flag("--no-motion-attitude", args->no_motion_attitude,
                               "Ego-motion: the planar motion alone in every frame, rocking or not (the paper's)"));
  cmd->add_flag("--stitch-only", args->stitch_only, "Write the bird's-eye views alone (no other stage, no results)");
  cmd->add_flag("--overlay", args->overlay,
                "Also write OUT/overlay/NNNNNN.png: the near-obstacle corners, the pad and the stages' status drawn on the BEV");
  cmd->callback([args] { RunProcess(*args); });
}

}  // namespace avm::sim
