#include "sim/scenario/generator.h"

#include <cmath>
#include <random>

#include "sim/scenario/trajectory.h"

namespace avm::sim {
namespace {

using nlohmann::json;

// Draws from one scenario's own generator (std::mt19937 is specified exactly;
// the distributions are written out here because the standard's are not).
class Draw {
 public:
  explicit Draw(uint64_t seed) : rng_(static_cast<uint32_t>(seed ^ (seed >> 32))) {}
  double Uniform(double lo, double hi) { return lo + (hi - lo) * (static_cast<double>(rng_()) / 4294967296.0); }
  int Index(int n) { return static_cast<int>(rng_() % static_cast<uint32_t>(n)); }
  bool Chance(double p) { return Uniform(0, 1) < p; }
  double Round(double v, double step = 0.01) { return std::round(v / step) / std::round(1 / step); }

 private:
  std::mt19937 rng_;
};

json Pose(double x, double y, double yaw_deg) { return {{"x_m", x}, {"y_m", y}, {"yaw_deg", yaw_deg}}; }

}  // namespace

std::vector<GeneratedScenario> GenerateScenarios(uint32_t seed, int count, const std::string& assets) {
  static const char* kGrounds[] = {"asphalt", "brick", "cement", "concrete", "parking_lot"};
  static const char* kMotions[] = {"straight", "tight_turn", "gentle_arc", "reverse", "stop_and_go"};
  static const char* kObstacles[] = {"none", "one_side", "both_sides"};
  std::vector<GeneratedScenario> out;
  for (int i = 0; i < count; ++i) {
    Draw d(static_cast<uint64_t>(seed) * 1000003ull + static_cast<uint64_t>(i));
    GeneratedScenario g;
    char name[64];
    std::snprintf(name, sizeof(name), "gen_%u_%03d", seed, i);
    g.name = name;
    const std::string ground = kGrounds[d.Index(5)];
    const std::string motion = kMotions[d.Index(5)];
    const std::string obstacles = kObstacles[d.Index(3)];
    const double speed = d.Round(d.Uniform(0.8, 2.5), 0.1);
    // The trajectory: about 3 to 4 s.
    json segments = json::array();
    std::vector<TrajectorySegment> segs;
    auto straight = [&](double length, bool reverse) {
      segments.push_back({{"type", "straight"}, {"length_m", length}, {"speed_mps", speed}, {"reverse", reverse}});
      TrajectorySegment s;
      s.length_m = length, s.speed_mps = speed, s.reverse = reverse;
      segs.push_back(s);
    };
    auto arc = [&](double radius, double turn_deg) {
      segments.push_back({{"type", "arc"}, {"radius_m", radius}, {"turn_deg", turn_deg}, {"speed_mps", speed}});
      TrajectorySegment s;
      s.kind = TrajectorySegment::Kind::kArc, s.radius_m = radius, s.turn_rad = turn_deg * M_PI / 180, s.speed_mps = speed;
      segs.push_back(s);
    };
    const double length = d.Round(std::max(2.5, 3.2 * speed), 0.1);
    if (motion == "straight") {
      straight(length, false);
    } else if (motion == "tight_turn") {
      const double r = d.Round(d.Uniform(4.0, 5.0), 0.1);
      arc(r, d.Round((d.Chance(0.5) ? 1 : -1) * std::min(90.0, length / r * 180 / M_PI), 1));
    } else if (motion == "gentle_arc") {
      const double r = d.Round(d.Uniform(8.0, 15.0), 0.1);
      arc(r, d.Round((d.Chance(0.5) ? 1 : -1) * length / r * 180 / M_PI, 1));
    } else if (motion == "reverse") {
      straight(length, true);
    } else {  // stop_and_go
      straight(d.Round(length / 2, 0.1), false);
      segments.push_back({{"type", "stop"}, {"duration_s", 1.0}});
      TrajectorySegment s;
      s.kind = TrajectorySegment::Kind::kStop, s.duration_s = 1.0;
      segs.push_back(s);
      straight(d.Round(length / 2, 0.1), false);
    }
    const Trajectory path(TrajectoryOptions{}, segs);
    // Obstacles beside the path, placed off poses along it.
    json objects = json::array();
    std::vector<std::string> tags = {ground, motion, obstacles};
    auto beside = [&](double t, double lateral, const json& object) {
      const PlanarPose p = path.PoseAt(t);
      json o = object;
      o["pose"] = Pose(d.Round(p.x_m - lateral * std::sin(p.yaw_rad) ),
                       d.Round(p.y_m + lateral * std::cos(p.yaw_rad) ),
                       d.Round(p.yaw_rad * 180 / M_PI + d.Uniform(-20, 20), 1));
      objects.push_back(o);
    };
    if (obstacles != "none") {
      const int n = 2 + d.Index(3);
      for (int k = 0; k < n; ++k) {
        const int side = obstacles == "one_side" ? 1 : (k % 2 ? -1 : 1);
        const int kind = d.Index(4);
        const double t = path.duration_s() * (k + 0.5) / n;
        if (kind == 0) {
          beside(t, side * d.Uniform(1.6, 2.6), {{"asset", assets + "/cone.gltf"}, {"class", "cone"}});
        } else if (kind == 1) {
          beside(t, side * d.Uniform(2.4, 2.9),
                 {{"asset", assets + "/car.gltf"}, {"class", "parked_car"},
                  {"paint_rgb", {d.Round(d.Uniform(0.05, 0.9)), d.Round(d.Uniform(0.05, 0.9)), d.Round(d.Uniform(0.05, 0.9))}}});
        } else if (kind == 2) {
          beside(t, side * d.Uniform(1.6, 2.6), {{"asset", assets + "/bollard.gltf"}, {"class", "bollard"}});
        } else {
          beside(t, side * d.Uniform(1.7, 2.6), {{"asset", assets + "/pedestrian.gltf"}, {"class", "pedestrian"}});
        }
      }
    }
    const bool pad = d.Chance(0.25);
    if (pad) {
      const PlanarPose p = path.PoseAt(0.75 * path.duration_s());
      objects.push_back({{"asset", assets + "/charging_pad.gltf"}, {"class", "charging_pad"},
                         {"pose", Pose(d.Round(p.x_m + 3.0 * std::cos(p.yaw_rad)), d.Round(p.y_m + 3.0 * std::sin(p.yaw_rad)),
                                       d.Round(p.yaw_rad * 180 / M_PI, 1))}});
      tags.push_back("pad");
    }
    const bool shadows = d.Chance(0.7);
    if (shadows) tags.push_back("shadows");
    json lighting = {{"sun_azimuth_deg", d.Round(d.Uniform(0, 360), 1)},
                     {"sun_elevation_deg", d.Round(d.Uniform(25, 70), 1)},
                     {"sun_strength", d.Round(d.Uniform(0.5, 0.9))},
                     {"ambient", d.Round(d.Uniform(0.3, 0.5))},
                     {"shadows", shadows}};
    json scenario = {{"name", g.name},
                     {"seed", seed * 1000u + static_cast<uint32_t>(i)},
                     {"frame_rate_hz", 10},
                     {"render", {{"resolution_scale", 0.5}}},
                     {"ground", {{"material", ground}, {"tile_m", 4.0}, {"m_per_px", 0.002}}},
                     {"lighting", lighting},
                     {"objects", objects},
                     {"trajectory", {{"segments", segments}}}};
    if (d.Chance(0.4)) {
      json effects = {{"noise_sigma", d.Round(d.Uniform(0.5, 2.5), 0.1)}, {"shot_noise", 0.04}};
      for (const char* cam : {"front", "rear", "left", "right"}) effects[cam] = {{"exposure_gain", d.Round(d.Uniform(0.85, 1.15))}};
      scenario["camera_effects"] = effects;
      tags.push_back("exposure");
    }
    if (d.Chance(0.3)) {
      scenario["bounce"] = {{"pitch_deg", d.Round(d.Uniform(0.2, 0.8))}, {"roll_deg", d.Round(d.Uniform(0.1, 0.5))},
                            {"period_s", d.Round(d.Uniform(0.8, 1.5))}};
      tags.push_back("bounce");
    }
    for (const std::string& t : tags) g.klass += (g.klass.empty() ? "" : " ") + t;
    scenario["description"] = "Generated (seed " + std::to_string(seed) + ", #" + std::to_string(i) + "): " + g.klass;
    // The issues' bars for what every scenario has: BEV (issue 4), ego-motion
    // (issue 6), near obstacles (issue 8).
    scenario["expect"] = {{"bev_seen_fraction", {{"min", 0.97}}},   {"bev_tile_shift_px", {{"max", 0.3}}},
                          {"motion_trans_rms_mm", {{"max", 3.0}}},   {"motion_yaw_rms_deg", {{"max", 0.05}}},
                          {"nod_accuracy", {{"min", 0.995}}},        {"nod_false_positive_rate", {{"max", 0.005}}}};
    g.json = scenario;
    out.push_back(std::move(g));
  }
  return out;
}

}  // namespace avm::sim
