#pragma once
// A scenario file: the world, the ego trajectory, the rig, rendering settings and
// the thresholds the run must meet. JSON, validated on load.

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/camera/rig.h"
#include "core/geometry/pose.h"
#include "sim/scenario/json_reader.h"
#include "sim/scenario/trajectory.h"

namespace avm::sim {

// A posed object; static (one keyframe) or moving along timed keyframes.
struct ObjectSpec {
  enum class Shape { kAsset, kBox, kSphere, kDisc, kCheckerboard };
  int id = 0;                 // instance id in the truth buffers, 1..65533
  std::string class_name;     // "cone", "checkerboard", ...
  Shape shape = Shape::kBox;
  std::string asset_path;     // kAsset: glTF file (resolved against the scenario's folder)
  std::array<double, 3> size_m = {1, 1, 1};         // kBox: x, y, z extent [m]
  double radius_m = 0.1;                            // kSphere, kDisc [m]
  int cols = 10, rows = 7;                          // kCheckerboard: squares
  double square_m = 0.08;                           // kCheckerboard: square size [m]
  std::array<double, 3> color_rgb = {0.8, 0.8, 0.8};  // linear 0..1
  std::optional<std::array<double, 3>> paint_rgb;  // kAsset: recolours its "paint" materials
  bool unlit = false;         // emit color_rgb regardless of lighting
  double scale = 1.0;         // uniform scale of the model
  struct Keyframe {
    double t_s = 0;
    Pose6 world_from_object;
  };
  std::vector<Keyframe> keyframes;  // sorted by time, at least one

  // Pose at time t: linear in position, slerp in rotation, held outside the keyframes.
  Eigen::Isometry3d WorldFromObjectAt(double t_s) const;
};

struct GroundSpec {
  std::string material = "asphalt";  // "asphalt" | "flat"
  double tile_m = 4.0;               // texture repeat period [m]
  double m_per_px = 0.002;           // texture resolution [m/texel]
  double half_size_m = 150.0;        // the plane spans +-half_size around the start
  std::array<double, 3> color_rgb = {0.5, 0.5, 0.5};  // "flat" colour
};

// The ego car's own body, drawn in the camera views (instance id kEgoId) and
// hidden in the truth top views; it casts its shadow like any object.
struct EgoBodySpec {
  bool visible = true;
  std::array<double, 3> paint_rgb = {0.75, 0.76, 0.78};
};

// Per-camera sensor effects, applied after rendering; truth buffers never change.
struct CameraEffectsSpec {
  double exposure_gain = 1.0;                     // multiplies linear intensity
  std::array<double, 3> wb_gain_rgb = {1, 1, 1};  // white-balance gains per channel
  double noise_sigma = 0.0;                       // read noise [8-bit DN], plus shot noise
  double shot_noise = 0.0;                        // shot-noise variance per DN of signal
  double vignetting = 0.0;                        // brightness loss at 90 degrees off-axis (0..1)
  double exposure_time_s = 0.0;                   // motion blur over this exposure [s]; 0 = none
  int jpeg_quality = 0;                           // 1..100: JPEG round trip; 0 = none
  bool Identity() const;
};

// Vehicle body bounce: sinusoidal pitch and roll about a point on the ground.
struct BounceSpec {
  double pitch_amplitude_rad = 0.0, roll_amplitude_rad = 0.0;
  double period_s = 1.0;
  double pivot_x_m = 1.4;  // vehicle-frame x of the pitch axis
};

// The body sitting off its calibrated attitude for the whole clip, as a loaded
// car does (a full boot: nose up, the rear sunk): a pitch and roll about a
// point on the ground, then the body lowered. Applied before the bounce.
struct LoadSpec {
  double pitch_rad = 0.0, roll_rad = 0.0;  // ISO 8855: positive pitch puts the nose down, positive roll the left side up
  double sink_m = 0.0;                     // the body this much lower
  double pivot_x_m = 1.4;                  // vehicle-frame x of the pitch axis
  bool Identity() const { return pitch_rad == 0 && roll_rad == 0 && sink_m == 0; }
};

// An injected fault (scenario key "faults"): what happens to a camera's images
// (or to the frames, or to the calibration the pipeline is given) and when.
struct FaultSpec {
  enum class Type {
    kBlack,           // the camera's image goes black
    kFrozen,          // the camera keeps delivering the image of the fault's first frame
    kDrop,            // no frames at all are delivered (the timestamps jump)
    kCalibrationYaw,  // the pipeline's rig has the camera yawed by `value` degrees (whole run)
    kLensBlob,        // a dark, soft blob of dirt on the lens
    kNoise,           // extra Gaussian noise of `value` DN
    kExposureJump,    // the image multiplied by `value`
  };
  Type type = Type::kBlack;
  std::optional<CameraId> camera;  // none: every camera
  double from_s = 0;
  double to_s = 1e9;
  double value = 0;                // see Type
  double u = 0.5, v = 0.5;         // kLensBlob: centre, fraction of the image width / height
  double radius = 0.1;             // kLensBlob: radius, fraction of the image height
  bool ActiveAt(double t_s) const { return t_s >= from_s && t_s < to_s; }
};
const char* FaultTypeName(FaultSpec::Type type);

struct LightingSpec {
  double sun_azimuth_rad = 0.6;     // direction towards the sun, from world +x towards +y [rad]
  double sun_elevation_rad = 0.9;   // above the horizon [rad]
  double sun_strength = 0.75;       // diffuse sun term
  double ambient = 0.45;            // sky ambient term
  bool shadows = true;              // shadow-mapped sun (objects and the ego car cast)
  Eigen::Vector3d SunDirectionInWorld() const;  // unit vector towards the sun
};

struct RenderSpec {
  double resolution_scale = 1.0;  // camera images scaled from the rig's resolution
  int cube_face_px = 0;           // cube face size; 0 = enough for the lens centre
  int anisotropy = 1;             // max anisotropic filtering of textures
  std::array<double, 3> sky_rgb = {0.70, 0.78, 0.88};
};

struct Scenario {
  std::string file;  // path it was loaded from
  std::string name;
  std::string description;
  uint32_t seed = 1;
  double frame_rate_hz = 10.0;
  double duration_s = 0.0;
  Rig rig;  // already scaled by render.resolution_scale
  GroundSpec ground;
  LightingSpec lighting;
  RenderSpec render;
  std::vector<ObjectSpec> objects;
  EgoBodySpec ego_body;
  std::array<CameraEffectsSpec, 4> camera_effects;  // indexed by CameraId
  BounceSpec bounce;
  LoadSpec load;
  std::vector<FaultSpec> faults;
  Trajectory trajectory{TrajectoryOptions{}, {}};
  nlohmann::json expect = nlohmann::json::object();  // thresholds, read by the evaluator

  int FrameCount() const;
  double FrameTime(int frame) const { return frame / frame_rate_hz; }
  // Renders at `scale` of the rig's full resolution instead of
  // render.resolution_scale (the verbs' --resolution-scale; 0.5: the CI size):
  // the rig's images and intrinsics scaled to match.
  void SetResolutionScale(double scale);
  // Exact ego pose: rear-axle centre on the ground, ISO 8855 axes, with the
  // body's load and bounce (pitch, roll) when the scenario has them.
  Eigen::Isometry3d WorldFromVehicleAt(double t_s) const;
};

// Loads and validates a scenario; throws ScenarioError naming the file and JSON path.
Scenario LoadScenario(const std::string& path);

}  // namespace avm::sim
