#include "sim/truth/frame_truth.h"

#include <cstdio>

namespace avm::sim {
namespace {

nlohmann::json PoseJson(const Pose6& p) {
  return {{"x_m", p.x_m}, {"y_m", p.y_m}, {"z_m", p.z_m},
          {"roll_rad", p.roll_rad}, {"pitch_rad", p.pitch_rad}, {"yaw_rad", p.yaw_rad}};
}

}  // namespace

FrameTruth MakeFrameTruth(const Scenario& s, const World& w, int frame) {
  FrameTruth t;
  t.frame = frame;
  t.t_s = s.FrameTime(frame);
  t.world_from_vehicle = ToPose6(s.WorldFromVehicleAt(t.t_s));
  for (size_t i = 0; i < w.objects.size(); ++i) {
    ObjectTruth o;
    o.id = w.objects[i].id;
    o.class_name = w.objects[i].class_name;
    o.world_from_object = ToPose6(w.objects[i].WorldFromObjectAt(t.t_s));
    o.footprint_world = w.FootprintAt(i, t.t_s, &o.height_m);
    t.objects.push_back(std::move(o));
  }
  return t;
}

nlohmann::json ToJson(const FrameTruth& t) {
  nlohmann::json objects = nlohmann::json::array();
  for (const ObjectTruth& o : t.objects) {
    nlohmann::json footprint = nlohmann::json::array();
    for (const Eigen::Vector2d& p : o.footprint_world) footprint.push_back({p.x(), p.y()});
    objects.push_back({{"id", o.id}, {"class", o.class_name}, {"world_from_object", PoseJson(o.world_from_object)},
                       {"footprint_world_m", footprint}, {"height_m", o.height_m}});
  }
  return {{"frame", t.frame}, {"t_s", t.t_s}, {"world_from_vehicle", PoseJson(t.world_from_vehicle)},
          {"objects", objects}};
}

std::string TumLine(double t, const Eigen::Isometry3d& m) {
  const Eigen::Quaterniond q(m.linear());
  const Eigen::Vector3d p = m.translation();
  char line[256];
  std::snprintf(line, sizeof(line), "%.6f %.9f %.9f %.9f %.12f %.12f %.12f %.12f", t, p.x(), p.y(), p.z(), q.x(),
                q.y(), q.z(), q.w());
  return line;
}

}  // namespace avm::sim
