#include "sim/scene/world.h"

#include <map>

#include <opencv2/imgproc.hpp>

#include "sim/scene/assets.h"
#include "sim/scene/gltf_io.h"
#include "sim/scene/primitives.h"
#include "sim/scene/textures.h"

namespace avm::sim {
namespace {

Model ModelFor(const ObjectSpec& o, std::map<std::string, Model>& assets, const std::string& scenario_file) {
  switch (o.shape) {
    case ObjectSpec::Shape::kAsset: {
      auto it = assets.find(o.asset_path);
      if (it == assets.end()) {
        try {
          it = assets.emplace(o.asset_path, LoadGltfModel(o.asset_path)).first;
        } catch (const std::exception& e) {
          throw ScenarioError(scenario_file + ": object " + std::to_string(o.id) + ": " + e.what());
        }
      }
      return it->second;
    }
    case ObjectSpec::Shape::kBox: return MakeBoxModel(o.size_m, o.color_rgb);
    case ObjectSpec::Shape::kSphere: return MakeSphereModel(o.radius_m, o.color_rgb, o.unlit);
    case ObjectSpec::Shape::kDisc: return MakeDiscModel(o.radius_m, o.color_rgb);
    case ObjectSpec::Shape::kCheckerboard: return MakeCheckerboardModel(o.cols, o.rows, o.square_m);
  }
  return {};
}

}  // namespace

World BuildWorld(const Scenario& s) {
  World w;
  const int texels = static_cast<int>(std::lround(s.ground.tile_m / s.ground.m_per_px));
  const std::string& m = s.ground.material;
  cv::Mat texture = m == "asphalt"       ? MakeAsphaltTexture(s.seed, texels, s.ground.m_per_px)
                    : m == "brick"       ? MakeBrickTexture(s.seed, texels, s.ground.m_per_px)
                    : m == "cement"      ? MakeCementTexture(s.seed, texels, s.ground.m_per_px)
                    : m == "concrete"    ? MakeConcreteTexture(s.seed, texels, s.ground.m_per_px)
                    : m == "parking_lot" ? MakeParkingLotTexture(s.seed, texels, s.ground.m_per_px)
                    : m == "epoxy"       ? MakeEpoxyTexture(s.seed, texels, s.ground.m_per_px)
                                         : MakeFlatTexture(s.ground.color_rgb[0], s.ground.color_rgb[1], s.ground.color_rgb[2]);
  const PlanarPose start = s.trajectory.PoseAt(0);
  w.ground = MakeGroundModel(texture, s.ground.tile_m, s.ground.half_size_m, start.x_m, start.y_m);
  if (s.ego_body.visible) {
    const VehicleBody& v = s.rig.vehicle;
    CarShape shape;
    // 2 cm inside the rig's body box: lights, plates and rims stand out up to
    // 1 cm, and the BEV masks exactly that box.
    shape.length_m = v.length_m - 0.02;
    shape.width_m = v.width_m - 0.02;
    shape.height_m = v.height_m;
    shape.wheelbase_m = v.wheelbase_m;
    shape.rear_overhang_m = v.rear_overhang_m - 0.01;  // axles stay where the rig has them
    shape.paint_rgb = s.ego_body.paint_rgb;
    w.ego_body = MakeCarModel(shape);
    w.ego_body->name = "ego";
    w.vehicle_from_ego_body = Eigen::Translation3d(0.5 * (v.FrontX() + v.RearX()), 0, 0);
  }
  std::map<std::string, Model> assets;
  for (const ObjectSpec& o : s.objects) {
    Model model = ModelFor(o, assets, s.file);
    for (Material& mat : model.materials) {
      mat.unlit = mat.unlit || o.unlit;
      if (o.paint_rgb && mat.name == "paint") {
        for (int k = 0; k < 3; ++k) mat.base_color[k] = static_cast<float>((*o.paint_rgb)[k]);
      }
    }
    if (o.scale != 1.0) {
      for (Primitive& p : model.primitives) {
        for (Vertex& v : p.vertices) {
          for (float& c : v.position) c = static_cast<float>(c * o.scale);
        }
      }
    }
    w.objects.push_back(o);
    w.object_models.push_back(std::move(model));
  }
  return w;
}

std::vector<Eigen::Vector2d> World::FootprintAt(size_t i, double t, double* height_m, double above_m) const {
  const Eigen::Isometry3d world_from_object = objects[i].WorldFromObjectAt(t);
  std::vector<cv::Point2f> points;
  double top = -1e30;
  auto add = [&](const Eigen::Vector3d& q) { points.emplace_back(static_cast<float>(q.x()), static_cast<float>(q.y())); };
  const std::vector<Eigen::Vector3d> positions = object_models[i].Positions();  // 3 per triangle
  for (size_t k = 0; k + 2 < positions.size(); k += 3) {
    const Eigen::Vector3d tri[3] = {world_from_object * positions[k], world_from_object * positions[k + 1],
                                    world_from_object * positions[k + 2]};
    // The triangle's part at or above `above_m`: its corners there and where
    // its edges cross that height (the hull of those is the part's hull).
    for (int e = 0; e < 3; ++e) {
      const Eigen::Vector3d& a = tri[e];
      const Eigen::Vector3d& b = tri[(e + 1) % 3];
      top = std::max(top, a.z());
      if (a.z() >= above_m) add(a);
      if ((a.z() - above_m) * (b.z() - above_m) < 0) add(a + (b - a) * ((above_m - a.z()) / (b.z() - a.z())));
    }
  }
  std::vector<cv::Point2f> hull;
  if (points.size() >= 3) cv::convexHull(points, hull, /*clockwise=*/false);
  std::vector<Eigen::Vector2d> out;
  for (const cv::Point2f& p : hull) out.emplace_back(p.x, p.y);
  if (height_m) *height_m = std::max(0.0, top);
  return out;
}

}  // namespace avm::sim
