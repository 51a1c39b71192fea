#include "sim/scenario/scenario.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <set>

namespace avm::sim {
namespace {

constexpr double kDeg = M_PI / 180.0;
namespace fs = std::filesystem;

Pose6 ReadPose(const JsonReader& r) {
  r.RequireObject();
  Pose6 p;
  p.x_m = r.Number("x_m", 0);
  p.y_m = r.Number("y_m", 0);
  p.z_m = r.Number("z_m", 0);
  p.roll_rad = r.Number("roll_deg", 0) * kDeg;
  p.pitch_rad = r.Number("pitch_deg", 0) * kDeg;
  p.yaw_rad = r.Number("yaw_deg", 0) * kDeg;
  r.RejectUnknownKeys();
  return p;
}

std::array<double, 3> ReadColor(const JsonReader& r, const std::string& key, std::array<double, 3> fallback) {
  if (!r.Has(key)) return (void)r.OptionalChild(key), fallback;
  const std::vector<double> v = r.Numbers(key, 3);
  for (double c : v) {
    if (c < 0 || c > 1) r.FailKey(key, "colour components must be in [0, 1], got " + std::to_string(c));
  }
  return {v[0], v[1], v[2]};
}

double Positive(const JsonReader& r, const std::string& key, double fallback) {
  const double v = r.Number(key, fallback);
  if (!(v > 0)) r.FailKey(key, "must be > 0, got " + std::to_string(v));
  return v;
}

ObjectSpec ReadObject(const JsonReader& r, const fs::path& folder) {
  r.RequireObject();
  ObjectSpec o;
  o.id = r.Int("id", 0);
  const std::string shape = r.String("shape", r.Has("asset") ? "asset" : "");
  if (shape == "asset") {
    o.shape = ObjectSpec::Shape::kAsset;
    const JsonReader asset = r.Child("asset");
    const fs::path path = folder / asset.AsString();
    if (!fs::is_regular_file(path)) asset.Fail("asset file not found: " + path.string());
    o.asset_path = path.string();
    o.class_name = path.stem().string();
  } else if (shape == "box") {
    o.shape = ObjectSpec::Shape::kBox;
    const std::vector<double> s = r.Numbers("size_m", 3);
    for (double v : s) if (!(v > 0)) r.FailKey("size_m", "sizes must be > 0");
    o.size_m = {s[0], s[1], s[2]};
    o.class_name = "box";
  } else if (shape == "sphere" || shape == "disc") {
    o.shape = shape == "sphere" ? ObjectSpec::Shape::kSphere : ObjectSpec::Shape::kDisc;
    o.radius_m = Positive(r, "radius_m", 0.1);
    o.class_name = shape == "sphere" ? "marker" : "disc";
  } else if (shape == "checkerboard") {
    o.shape = ObjectSpec::Shape::kCheckerboard;
    const std::vector<double> sq = r.Numbers("squares", 2);
    if (sq[0] < 3 || sq[1] < 3 || sq[0] != std::floor(sq[0]) || sq[1] != std::floor(sq[1])) {
      r.FailKey("squares", "expected two integers >= 3");
    }
    o.cols = static_cast<int>(sq[0]);
    o.rows = static_cast<int>(sq[1]);
    o.square_m = Positive(r, "square_m", 0.08);
    o.class_name = "checkerboard";
  } else if (shape.empty()) {
    r.Fail("object needs \"asset\" or \"shape\" (box, sphere, disc, checkerboard)");
  } else {
    r.FailKey("shape", "unknown shape \"" + shape + "\" (box, sphere, disc, checkerboard, asset)");
  }
  o.class_name = r.String("class", o.class_name);
  o.color_rgb = ReadColor(r, "color_rgb", o.color_rgb);
  if (r.Has("paint_rgb")) {
    if (o.shape != ObjectSpec::Shape::kAsset) r.FailKey("paint_rgb", "only assets have paint (use color_rgb for shapes)");
    o.paint_rgb = ReadColor(r, "paint_rgb", {0, 0, 0});
  }
  o.unlit = r.Bool("unlit", false);
  o.scale = Positive(r, "scale", 1.0);
  const auto pose = r.OptionalChild("pose");
  const auto keys = r.OptionalChild("keyframes");
  if (pose && keys) r.Fail("give either \"pose\" or \"keyframes\", not both");
  if (pose) o.keyframes.push_back({0.0, ReadPose(*pose)});
  if (keys) {
    for (const JsonReader& k : keys->Elements()) {
      k.RequireObject();
      ObjectSpec::Keyframe kf;
      kf.t_s = k.Number("t_s");
      kf.world_from_object = ReadPose(k.Child("pose"));
      k.RejectUnknownKeys();
      if (!o.keyframes.empty() && kf.t_s <= o.keyframes.back().t_s) k.FailKey("t_s", "keyframe times must increase");
      o.keyframes.push_back(kf);
    }
    if (o.keyframes.empty()) keys->Fail("at least one keyframe is needed");
  }
  if (o.keyframes.empty()) o.keyframes.push_back({0.0, Pose6{}});
  r.RejectUnknownKeys();
  return o;
}

void ReadCameraEffects(const JsonReader& r, CameraEffectsSpec& e) {
  e.exposure_gain = Positive(r, "exposure_gain", e.exposure_gain);
  if (r.Has("wb_gain_rgb")) {
    const std::vector<double> g = r.Numbers("wb_gain_rgb", 3);
    for (double v : g) if (!(v > 0 && v <= 4)) r.FailKey("wb_gain_rgb", "gains must be in (0, 4]");
    e.wb_gain_rgb = {g[0], g[1], g[2]};
  }
  e.noise_sigma = r.Number("noise_sigma", e.noise_sigma);
  if (e.noise_sigma < 0 || e.noise_sigma > 64) r.FailKey("noise_sigma", "must be in [0, 64] DN");
  e.shot_noise = r.Number("shot_noise", e.shot_noise);
  if (e.shot_noise < 0 || e.shot_noise > 4) r.FailKey("shot_noise", "must be in [0, 4] DN per DN");
  e.vignetting = r.Number("vignetting", e.vignetting);
  if (e.vignetting < 0 || e.vignetting > 1) r.FailKey("vignetting", "must be in [0, 1]");
  e.exposure_time_s = r.Number("exposure_time_s", e.exposure_time_s);
  if (e.exposure_time_s < 0 || e.exposure_time_s > 0.1) r.FailKey("exposure_time_s", "must be in [0, 0.1] s");
  e.jpeg_quality = r.Int("jpeg_quality", e.jpeg_quality);
  if (e.jpeg_quality < 0 || e.jpeg_quality > 100) r.FailKey("jpeg_quality", "must be in [0, 100] (0 = off)");
}

Trajectory ReadTrajectory(const JsonReader& r) {
  r.RequireObject();
  TrajectoryOptions options;
  if (const auto start = r.OptionalChild("start")) {
    start->RequireObject();
    options.start.x_m = start->Number("x_m", 0);
    options.start.y_m = start->Number("y_m", 0);
    options.start.yaw_rad = start->Number("yaw_deg", 0) * kDeg;
    start->RejectUnknownKeys();
  }
  options.accel_mps2 = Positive(r, "accel_mps2", options.accel_mps2);
  std::vector<TrajectorySegment> segments;
  if (const auto list = r.OptionalChild("segments")) {
    for (const JsonReader& s : list->Elements()) {
      s.RequireObject();
      TrajectorySegment seg;
      const std::string type = s.String("type");
      if (type == "straight") {
        seg.kind = TrajectorySegment::Kind::kStraight;
        seg.length_m = Positive(s, "length_m", 1);
      } else if (type == "arc") {
        seg.kind = TrajectorySegment::Kind::kArc;
        seg.radius_m = Positive(s, "radius_m", 1);
        seg.turn_rad = s.Number("turn_deg") * kDeg;
        if (seg.turn_rad == 0) s.FailKey("turn_deg", "must not be 0");
      } else if (type == "stop") {
        seg.kind = TrajectorySegment::Kind::kStop;
        seg.duration_s = Positive(s, "duration_s", 1);
      } else {
        s.FailKey("type", "unknown segment type \"" + type + "\" (straight, arc, stop)");
      }
      if (seg.kind != TrajectorySegment::Kind::kStop) {
        seg.speed_mps = Positive(s, "speed_mps", 1);
        seg.reverse = s.Bool("reverse", false);
      }
      s.RejectUnknownKeys();
      segments.push_back(seg);
    }
  }
  r.RejectUnknownKeys();
  try {
    return Trajectory(options, segments);
  } catch (const std::invalid_argument& e) {
    r.Fail(e.what());
  }
}

}  // namespace

Eigen::Isometry3d ObjectSpec::WorldFromObjectAt(double t) const {
  if (keyframes.size() == 1 || t <= keyframes.front().t_s) return ToIsometry(keyframes.front().world_from_object);
  if (t >= keyframes.back().t_s) return ToIsometry(keyframes.back().world_from_object);
  size_t i = 1;
  while (keyframes[i].t_s < t) ++i;
  const Keyframe& a = keyframes[i - 1];
  const Keyframe& b = keyframes[i];
  const double w = (t - a.t_s) / (b.t_s - a.t_s);
  const Eigen::Isometry3d ta = ToIsometry(a.world_from_object), tb = ToIsometry(b.world_from_object);
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = Eigen::Quaterniond(ta.linear()).slerp(w, Eigen::Quaterniond(tb.linear())).toRotationMatrix();
  out.translation() = (1 - w) * ta.translation() + w * tb.translation();
  return out;
}

Eigen::Vector3d LightingSpec::SunDirectionInWorld() const {
  return {std::cos(sun_elevation_rad) * std::cos(sun_azimuth_rad),
          std::cos(sun_elevation_rad) * std::sin(sun_azimuth_rad), std::sin(sun_elevation_rad)};
}

void Scenario::SetResolutionScale(double scale) {
  rig = rig.Scaled(scale / render.resolution_scale);
  render.resolution_scale = scale;
}

int Scenario::FrameCount() const {
  return static_cast<int>(std::floor(duration_s * frame_rate_hz + 1e-9)) + 1;
}

namespace {

// The body turned by pitch (about y) and roll (about x) about the point
// (pivot_x, 0, 0) on the ground.
Eigen::Isometry3d TurnedAbout(double pitch_rad, double roll_rad, double pivot_x_m) {
  const Eigen::Matrix3d r =
      (Eigen::AngleAxisd(pitch_rad, Eigen::Vector3d::UnitY()) * Eigen::AngleAxisd(roll_rad, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  Eigen::Isometry3d body = Eigen::Isometry3d::Identity();
  body.linear() = r;
  const Eigen::Vector3d pivot(pivot_x_m, 0, 0);
  body.translation() = pivot - r * pivot;
  return body;
}

}  // namespace

Eigen::Isometry3d Scenario::WorldFromVehicleAt(double t) const {
  const PlanarPose p = trajectory.PoseAt(t);
  Pose6 pose;
  pose.x_m = p.x_m;
  pose.y_m = p.y_m;
  pose.yaw_rad = p.yaw_rad;
  Eigen::Isometry3d world_from_vehicle = ToIsometry(pose);
  if (!load.Identity()) {
    Eigen::Isometry3d body = TurnedAbout(load.pitch_rad, load.roll_rad, load.pivot_x_m);
    body.translation().z() -= load.sink_m;
    world_from_vehicle = world_from_vehicle * body;
  }
  if (bounce.pitch_amplitude_rad != 0 || bounce.roll_amplitude_rad != 0) {
    const double phase = 2 * M_PI * t / bounce.period_s;
    // Pitch and roll out of phase, as a car on uneven ground rocks.
    world_from_vehicle = world_from_vehicle * TurnedAbout(bounce.pitch_amplitude_rad * std::sin(phase),
                                                          bounce.roll_amplitude_rad * std::sin(phase + 0.5 * M_PI + 0.3),
                                                          bounce.pivot_x_m);
  }
  return world_from_vehicle;
}

bool CameraEffectsSpec::Identity() const {
  return exposure_gain == 1.0 && wb_gain_rgb == std::array<double, 3>{1, 1, 1} && noise_sigma == 0 &&
         shot_noise == 0 && vignetting == 0 && exposure_time_s == 0 && jpeg_quality == 0;
}

namespace {

FaultSpec ReadFault(const JsonReader& f) {
  f.RequireObject();
  FaultSpec spec;
  using T = FaultSpec::Type;
  const std::string type = f.String("type");
  const std::vector<std::pair<const char*, T>> types = {
      {"black", T::kBlack}, {"frozen", T::kFrozen}, {"drop", T::kDrop}, {"calibration_yaw", T::kCalibrationYaw},
      {"lens_blob", T::kLensBlob}, {"noise", T::kNoise}, {"exposure_jump", T::kExposureJump}};
  bool known = false;
  for (const auto& [name, t] : types) {
    if (type == name) spec.type = t, known = true;
  }
  if (!known) f.FailKey("type", "\"" + type + "\" is not one of black, frozen, drop, calibration_yaw, lens_blob, noise, exposure_jump");
  if (f.Has("camera")) {
    const std::string name = f.String("camera");
    for (CameraId id : kAllCameras) {
      if (name == CameraName(id)) spec.camera = id;
    }
    if (!spec.camera) f.FailKey("camera", "\"" + name + "\" is not one of front, rear, left, right");
  }
  const bool per_camera = spec.type != T::kDrop && spec.type != T::kNoise;
  if (per_camera && !spec.camera) f.FailKey("camera", std::string("a ") + type + " fault needs a camera");
  if (spec.type == T::kDrop && spec.camera) f.FailKey("camera", "a drop fault stops every camera; no camera key");
  if (spec.type == T::kCalibrationYaw) {
    if (f.Has("from_s") || f.Has("to_s")) f.FailKey("from_s", "a calibration error lasts the whole run; no from_s / to_s");
    spec.value = f.Number("deg");
    if (!(std::abs(spec.value) <= 10)) f.FailKey("deg", "must be within +-10 degrees");
  } else {
    spec.from_s = f.Number("from_s", 0);
    spec.to_s = f.Number("to_s", 1e9);
    if (!(spec.from_s >= 0)) f.FailKey("from_s", "must be >= 0");
    if (!(spec.to_s > spec.from_s)) f.FailKey("to_s", "must be after from_s");
  }
  if (spec.type == T::kNoise) {
    spec.value = f.Number("sigma");
    if (!(spec.value > 0 && spec.value <= 100)) f.FailKey("sigma", "must be in (0, 100] DN");
  }
  if (spec.type == T::kExposureJump) {
    spec.value = f.Number("gain");
    if (!(spec.value > 0 && spec.value <= 10)) f.FailKey("gain", "must be in (0, 10]");
  }
  if (spec.type == T::kLensBlob) {
    spec.u = f.Number("u", spec.u);
    spec.v = f.Number("v", spec.v);
    spec.radius = f.Number("radius", spec.radius);
    if (!(spec.u >= 0 && spec.u <= 1)) f.FailKey("u", "must be in [0, 1]");
    if (!(spec.v >= 0 && spec.v <= 1)) f.FailKey("v", "must be in [0, 1]");
    if (!(spec.radius > 0 && spec.radius <= 1)) f.FailKey("radius", "must be in (0, 1]");
  }
  f.RejectUnknownKeys();
  return spec;
}

}  // namespace

const char* FaultTypeName(FaultSpec::Type type) {
  switch (type) {
    case FaultSpec::Type::kBlack: return "black";
    case FaultSpec::Type::kFrozen: return "frozen";
    case FaultSpec::Type::kDrop: return "drop";
    case FaultSpec::Type::kCalibrationYaw: return "calibration_yaw";
    case FaultSpec::Type::kLensBlob: return "lens_blob";
    case FaultSpec::Type::kNoise: return "noise";
    case FaultSpec::Type::kExposureJump: return "exposure_jump";
  }
  return "?";
}

Scenario LoadScenario(const std::string& path) {
  const nlohmann::json root = JsonReader::ParseFile(path);
  const JsonReader r(&root, path, "$");
  r.RequireObject();
  const fs::path folder = fs::path(path).parent_path();
  Scenario s;
  s.file = path;
  s.name = r.String("name", fs::path(path).stem().string());
  s.description = r.String("description", "");
  const int seed = r.Int("seed", 1);
  if (seed < 0) r.FailKey("seed", "must be >= 0");
  s.seed = static_cast<uint32_t>(seed);
  s.frame_rate_hz = Positive(r, "frame_rate_hz", 10.0);

  if (const auto render = r.OptionalChild("render")) {
    render->RequireObject();
    s.render.resolution_scale = Positive(*render, "resolution_scale", 1.0);
    if (s.render.resolution_scale > 4) render->FailKey("resolution_scale", "must be <= 4");
    s.render.cube_face_px = render->Int("cube_face_px", 0);
    if (s.render.cube_face_px < 0 || s.render.cube_face_px > 4096) render->FailKey("cube_face_px", "must be in [0, 4096]");
    s.render.anisotropy = render->Int("anisotropy", s.render.anisotropy);
    if (s.render.anisotropy < 1 || s.render.anisotropy > 16) render->FailKey("anisotropy", "must be in [1, 16]");
    s.render.sky_rgb = ReadColor(*render, "sky_rgb", s.render.sky_rgb);
    render->RejectUnknownKeys();
  }

  const std::string rig = r.String("rig", "default");
  if (rig == "default") {
    s.rig = DefaultRig();
  } else {
    const fs::path rig_path = folder / rig;
    try {
      s.rig = LoadRig(rig_path.string());
    } catch (const std::exception& e) {
      r.FailKey("rig", e.what());
    }
  }
  if (s.render.resolution_scale != 1.0) s.rig = s.rig.Scaled(s.render.resolution_scale);

  if (const auto ground = r.OptionalChild("ground")) {
    ground->RequireObject();
    s.ground.material = ground->String("material", s.ground.material);
    static const std::set<std::string> kMaterials = {"asphalt", "brick", "cement", "concrete", "parking_lot", "epoxy", "flat"};
    if (!kMaterials.count(s.ground.material)) {
      ground->FailKey("material", "unknown material \"" + s.ground.material +
                                      "\" (asphalt, brick, cement, concrete, parking_lot, epoxy, flat)");
    }
    s.ground.tile_m = Positive(*ground, "tile_m", s.ground.tile_m);
    s.ground.m_per_px = Positive(*ground, "m_per_px", s.ground.m_per_px);
    if (s.ground.tile_m / s.ground.m_per_px > 4096) ground->Fail("tile_m / m_per_px must be <= 4096 texels");
    s.ground.half_size_m = Positive(*ground, "half_size_m", s.ground.half_size_m);
    s.ground.color_rgb = ReadColor(*ground, "color_rgb", s.ground.color_rgb);
    ground->RejectUnknownKeys();
  }

  if (const auto light = r.OptionalChild("lighting")) {
    light->RequireObject();
    s.lighting.sun_azimuth_rad = light->Number("sun_azimuth_deg", s.lighting.sun_azimuth_rad / kDeg) * kDeg;
    s.lighting.sun_elevation_rad = light->Number("sun_elevation_deg", s.lighting.sun_elevation_rad / kDeg) * kDeg;
    if (s.lighting.sun_elevation_rad <= 0 || s.lighting.sun_elevation_rad > M_PI / 2) {
      light->FailKey("sun_elevation_deg", "must be in (0, 90]");
    }
    s.lighting.sun_strength = light->Number("sun_strength", s.lighting.sun_strength);
    s.lighting.ambient = light->Number("ambient", s.lighting.ambient);
    if (s.lighting.sun_strength < 0) light->FailKey("sun_strength", "must be >= 0");
    if (s.lighting.ambient < 0) light->FailKey("ambient", "must be >= 0");
    s.lighting.shadows = light->Bool("shadows", s.lighting.shadows);
    light->RejectUnknownKeys();
  }

  if (const auto ego = r.OptionalChild("ego_body")) {
    ego->RequireObject();
    s.ego_body.visible = ego->Bool("visible", s.ego_body.visible);
    s.ego_body.paint_rgb = ReadColor(*ego, "paint_rgb", s.ego_body.paint_rgb);
    ego->RejectUnknownKeys();
  }

  if (const auto effects = r.OptionalChild("camera_effects")) {
    // Keys at the top apply to every camera; "front", "rear", "left", "right"
    // override them per camera.
    effects->RequireObject();
    CameraEffectsSpec all;
    ReadCameraEffects(*effects, all);
    for (CameraId id : kAllCameras) {
      CameraEffectsSpec& e = s.camera_effects[Index(id)];
      e = all;
      if (const auto one = effects->OptionalChild(CameraName(id))) {
        one->RequireObject();
        ReadCameraEffects(*one, e);
        one->RejectUnknownKeys();
      }
    }
    effects->RejectUnknownKeys();
  }

  if (const auto bounce = r.OptionalChild("bounce")) {
    bounce->RequireObject();
    s.bounce.pitch_amplitude_rad = bounce->Number("pitch_deg", 0) * kDeg;
    s.bounce.roll_amplitude_rad = bounce->Number("roll_deg", 0) * kDeg;
    if (std::abs(s.bounce.pitch_amplitude_rad) > 5 * kDeg) bounce->FailKey("pitch_deg", "must be within +-5 degrees");
    if (std::abs(s.bounce.roll_amplitude_rad) > 5 * kDeg) bounce->FailKey("roll_deg", "must be within +-5 degrees");
    s.bounce.period_s = Positive(*bounce, "period_s", s.bounce.period_s);
    s.bounce.pivot_x_m = bounce->Number("pivot_x_m", s.bounce.pivot_x_m);
    bounce->RejectUnknownKeys();
  }

  if (const auto load = r.OptionalChild("load")) {
    load->RequireObject();
    s.load.pitch_rad = load->Number("pitch_deg", 0) * kDeg;
    s.load.roll_rad = load->Number("roll_deg", 0) * kDeg;
    s.load.sink_m = load->Number("sink_m", 0);
    if (std::abs(s.load.pitch_rad) > 3 * kDeg) load->FailKey("pitch_deg", "must be within +-3 degrees");
    if (std::abs(s.load.roll_rad) > 3 * kDeg) load->FailKey("roll_deg", "must be within +-3 degrees");
    if (std::abs(s.load.sink_m) > 0.15) load->FailKey("sink_m", "must be within +-0.15 m");
    s.load.pivot_x_m = load->Number("pivot_x_m", s.load.pivot_x_m);
    load->RejectUnknownKeys();
  }

  if (const auto faults = r.OptionalChild("faults")) {
    for (const JsonReader& f : faults->Elements()) s.faults.push_back(ReadFault(f));
  }

  if (const auto objects = r.OptionalChild("objects")) {
    std::set<int> ids;
    int next_id = 1;
    std::vector<JsonReader> list = objects->Elements();
    for (const JsonReader& o : list) {
      ObjectSpec spec = ReadObject(o, folder);
      if (spec.id == 0) {
        while (ids.count(next_id)) ++next_id;
        spec.id = next_id;
      }
      if (spec.id < 1 || spec.id > 65533) o.FailKey("id", "must be in [1, 65533], got " + std::to_string(spec.id));
      if (!ids.insert(spec.id).second) o.FailKey("id", "duplicate id " + std::to_string(spec.id));
      s.objects.push_back(std::move(spec));
    }
  }

  if (const auto trajectory = r.OptionalChild("trajectory")) s.trajectory = ReadTrajectory(*trajectory);
  s.duration_s = s.trajectory.duration_s();
  if (r.Has("duration_s")) {
    s.duration_s = r.Number("duration_s");
    if (s.duration_s < 0) r.FailKey("duration_s", "must be >= 0");
  } else {
    (void)r.OptionalChild("duration_s");
  }
  if (s.FrameCount() > 100000) r.Fail("more than 100000 frames");
  if (const auto expect = r.OptionalChild("expect")) {
    expect->RequireObject();
    s.expect = expect->node();
  }
  r.RejectUnknownKeys();
  return s;
}

}  // namespace avm::sim
