// Renderer against exact geometry: marker centroids, distances, ids, top view, determinism.
#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/geometry/pose.h"
#include "sim/render/renderer.h"
#include "sim/scene/primitives.h"
#include "sim/truth/frame_truth.h"

namespace avm::sim {
namespace {

constexpr double kDeg = M_PI / 180.0;

GlContext& Context() {
  static std::unique_ptr<GlContext> context = CreateOsMesaContext();
  return *context;
}

ObjectSpec Sphere(int id, const Eigen::Vector3d& at, double radius) {
  ObjectSpec o;
  o.id = id;
  o.class_name = "marker";
  o.shape = ObjectSpec::Shape::kSphere;
  o.radius_m = radius;
  o.unlit = true;
  o.color_rgb = {1, 1, 1};
  Pose6 p;
  p.x_m = at.x();
  p.y_m = at.y();
  p.z_m = at.z();
  o.keyframes = {{0.0, p}};
  return o;
}

World WorldOf(const std::vector<ObjectSpec>& objects, bool black_ground) {
  World w;
  if (black_ground) {
    w.ground = MakeGroundModel(cv::Mat(4, 4, CV_8UC4, cv::Scalar(0, 0, 0, 255)), 1.0, 100.0, 0, 0);
  }
  for (const ObjectSpec& o : objects) {
    w.objects.push_back(o);
    w.object_models.push_back(MakeSphereModel(o.radius_m, o.color_rgb, o.unlit, 48));
  }
  return w;
}

RendererOptions BlackSky() {
  RendererOptions o;
  o.sky_rgb = {0, 0, 0};
  return o;
}

// Intensity-weighted centroid of the pixels inside a window.
Eigen::Vector2d Centroid(const cv::Mat& bgr, const Eigen::Vector2d& around, int half) {
  cv::Mat grey;
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  double sx = 0, sy = 0, sw = 0;
  const int u0 = static_cast<int>(std::round(around.x())), v0 = static_cast<int>(std::round(around.y()));
  for (int v = std::max(0, v0 - half); v <= std::min(grey.rows - 1, v0 + half); ++v) {
    for (int u = std::max(0, u0 - half); u <= std::min(grey.cols - 1, u0 + half); ++u) {
      const double w = grey.at<uint8_t>(v, u);
      sx += w * u;
      sy += w * v;
      sw += w;
    }
  }
  return sw > 0 ? Eigen::Vector2d(sx / sw, sy / sw) : Eigen::Vector2d(-1e9, -1e9);
}

// Centroid of the exact image of a sphere: supersampled coverage of every pixel
// whose rays hit it (what a perfect renderer would draw).
Eigen::Vector2d CoverageCentroid(const KannalaBrandtCamera& lens, const Eigen::Vector3d& centre, double radius,
                                 const Eigen::Vector2d& around, int half) {
  constexpr int kSub = 6;
  const double cos_limit = std::cos(std::asin(radius / centre.norm()));
  const Eigen::Vector3d axis = centre.normalized();
  double sx = 0, sy = 0, sw = 0;
  for (int v = static_cast<int>(around.y()) - half; v <= static_cast<int>(around.y()) + half; ++v) {
    for (int u = static_cast<int>(around.x()) - half; u <= static_cast<int>(around.x()) + half; ++u) {
      int hits = 0;
      for (int i = 0; i < kSub; ++i) {
        for (int j = 0; j < kSub; ++j) {
          const auto ray = lens.Unproject({u - 0.5 + (i + 0.5) / kSub, v - 0.5 + (j + 0.5) / kSub});
          if (ray && ray->dot(axis) >= cos_limit) ++hits;
        }
      }
      sx += hits * u;
      sy += hits * v;
      sw += hits;
    }
  }
  return {sx / sw, sy / sw};
}

// Markers at known points across every camera's field of view, including past 85 degrees.
TEST(Renderer, MarkerCentroidsMatchProjection) {
  const Rig rig = DefaultRig();
  const double thetas_deg[] = {0, 30, 60, 80, 86, 90, 93};
  for (CameraId id : kAllCameras) {
    const RigCamera& cam = rig.camera(id);
    std::vector<ObjectSpec> markers;
    std::vector<Eigen::Vector3d> points_in_cam;
    int next = 1;
    for (size_t ring = 0; ring < std::size(thetas_deg); ++ring) {
      const double theta = thetas_deg[ring];
      // Rings are rotated against each other so that no two markers share a window.
      for (double phi0 : {0.0, 90.0, 180.0, 270.0}) {
        const double phi = phi0 + 23.0 * ring;
        if (theta == 0 && phi0 != 0.0) continue;
        const Eigen::Vector3d ray(std::sin(theta * kDeg) * std::cos(phi * kDeg), std::sin(theta * kDeg) * std::sin(phi * kDeg),
                                  std::cos(theta * kDeg));
        const Eigen::Vector3d p_cam = ray * 2.0;
        const auto px = cam.lens.Project(p_cam);
        if (!px || px->x() < 15 || px->y() < 15 || px->x() > cam.lens.width - 16 || px->y() > cam.lens.height - 16) continue;
        points_in_cam.push_back(p_cam);
        markers.push_back(Sphere(next++, cam.vehicle_from_camera * p_cam, 0.025));
      }
    }
    ASSERT_GE(markers.size(), 10u) << CameraName(id);
    const World world = WorldOf(markers, /*black_ground=*/false);
    Renderer renderer(Context(), world, rig, LightingSpec{}, BlackSky());
    const CameraImages img = renderer.RenderCamera(id, Eigen::Isometry3d::Identity(), 0.0);
    int past_85 = 0;
    double worst = 0;
    for (size_t i = 0; i < points_in_cam.size(); ++i) {
      const Eigen::Vector2d expected = *cam.lens.Project(points_in_cam[i]);
      const Eigen::Vector2d got = Centroid(img.bgr, expected, 12);
      const double theta = std::atan2(points_in_cam[i].head<2>().norm(), points_in_cam[i].z()) / kDeg;
      past_85 += theta > 85;
      worst = std::max(worst, (got - expected).norm());
      const Eigen::Vector2d ideal = CoverageCentroid(cam.lens, points_in_cam[i], 0.025, expected, 12);
      EXPECT_LT((got - expected).norm(), 0.25)
          << CameraName(id) << " marker at theta " << theta << " deg: expected " << expected.transpose() << " got "
          << got.transpose() << " ideal " << ideal.transpose();
    }
    EXPECT_GT(past_85, 0) << CameraName(id);
    std::printf("%s: %zu markers (%d past 85 deg), worst centroid error %.3f px\n", CameraName(id), points_in_cam.size(),
                past_85, worst);
  }
}

// Ray-plane distances of ground pixels, and ids/distances of pixels that hit a sphere.
TEST(Renderer, DistanceAndIdBuffersAreExact) {
  const Rig rig = DefaultRig();
  Pose6 ego;
  ego.x_m = 3.0;
  ego.y_m = -1.0;
  ego.yaw_rad = 0.4;
  const Eigen::Isometry3d world_from_vehicle = ToIsometry(ego);
  const Eigen::Vector3d centre = world_from_vehicle * Eigen::Vector3d(5.5, 0.5, 0.5);
  const double radius = 0.45;
  World world = WorldOf({Sphere(7, centre, radius)}, /*black_ground=*/false);
  world.ground = MakeGroundModel(cv::Mat(8, 8, CV_8UC4, cv::Scalar(90, 90, 90, 255)), 1.0, 100.0, 0, 0);
  Renderer renderer(Context(), world, rig, LightingSpec{}, RendererOptions{});
  for (CameraId id : kAllCameras) {
    const RigCamera& cam = rig.camera(id);
    const CameraImages img = renderer.RenderCamera(id, world_from_vehicle, 0.0);
    const Eigen::Isometry3d world_from_cam = world_from_vehicle * cam.vehicle_from_camera;
    const Eigen::Vector3d o = world_from_cam.translation();
    double worst_ground = 0, worst_sphere = 0;
    int ground = 0, sphere = 0, id_mismatch = 0;
    cv::Mat want_id(img.bgr.size(), CV_16U, cv::Scalar(kSkyId));
    cv::Mat want_t(img.bgr.size(), CV_64F, cv::Scalar(0.0));
    cv::Mat grazing(img.bgr.size(), CV_8U, cv::Scalar(0));
    for (int v = 0; v < img.bgr.rows; ++v) {
      for (int u = 0; u < img.bgr.cols; ++u) {
        const auto ray_cam = cam.lens.Unproject(Eigen::Vector2d(u, v));
        if (!ray_cam) continue;
        const Eigen::Vector3d r = world_from_cam.linear() * *ray_cam;
        // Analytic hits: the sphere (nearest root) and the ground plane (100 m square).
        const Eigen::Vector3d oc = o - centre;
        const double b = oc.dot(r), c = oc.squaredNorm() - radius * radius, disc = b * b - c;
        const double t_sphere = disc >= 0 ? -b - std::sqrt(disc) : -1;
        double t_ground = r.z() < 0 ? -o.z() / r.z() : -1;
        if (t_ground > 0 && (o + t_ground * r).head<2>().cwiseAbs().maxCoeff() > 100.0) t_ground = -1;
        if (t_sphere > 0 && (t_ground < 0 || t_sphere < t_ground)) {
          want_id.at<uint16_t>(v, u) = 7;
          want_t.at<double>(v, u) = t_sphere;
          // The sphere is tessellated (48 x 24 facets, sagitta ~1 mm); away from
          // grazing incidence its facet distances stay within a few millimetres.
          grazing.at<uint8_t>(v, u) = -(o + t_sphere * r - centre).normalized().dot(r) < 0.5;
        } else if (t_ground > 0) {
          want_id.at<uint16_t>(v, u) = kGroundId;
          want_t.at<double>(v, u) = t_ground;
        }
      }
    }
    for (int v = 1; v + 1 < img.bgr.rows; ++v) {
      for (int u = 1; u + 1 < img.bgr.cols; ++u) {
        const uint16_t want = want_id.at<uint16_t>(v, u);
        const uint16_t got_id = img.instance_id.at<uint16_t>(v, u);
        const float got_d = img.distance_m.at<float>(v, u);
        // A pixel next to a silhouette (in the analytic image) may go either way.
        bool edge = false;
        for (int dv = -1; dv <= 1; ++dv)
          for (int du = -1; du <= 1; ++du) edge = edge || want_id.at<uint16_t>(v + dv, u + du) != want;
        if (got_id != want) {
          id_mismatch += !edge;
          continue;
        }
        if (want == kGroundId && want_t.at<double>(v, u) < 30.0) {
          worst_ground = std::max(worst_ground, std::abs(got_d - want_t.at<double>(v, u)));
          ++ground;
        } else if (want == 7 && !grazing.at<uint8_t>(v, u)) {
          worst_sphere = std::max(worst_sphere, std::abs(got_d - want_t.at<double>(v, u)));
          ++sphere;
        }
      }
    }
    EXPECT_GT(ground, 100000) << CameraName(id);
    EXPECT_LT(worst_ground, 1e-3) << CameraName(id);
    EXPECT_EQ(id_mismatch, 0) << CameraName(id);
    std::printf("%s: %d ground pixels, worst distance error %.2e m; %d sphere pixels, worst %.2e m\n", CameraName(id),
                ground, worst_ground, sphere, worst_sphere);
    if (sphere > 0) {
      EXPECT_LT(worst_sphere, 0.005) << CameraName(id);
    }
  }
}

TEST(Renderer, TopViewPutsGroundFeaturesWhereTheBevGeometrySays) {
  const Rig rig = DefaultRig();
  Pose6 ego;
  ego.x_m = -2.0;
  ego.y_m = 4.0;
  ego.yaw_rad = 1.1;
  const Eigen::Isometry3d world_from_vehicle = ToIsometry(ego);
  const BevGeometry bev = DefaultBev(rig);
  const std::vector<Eigen::Vector2d> spots_in_vehicle = {{4.1, 2.3}, {-2.2, -3.05}, {1.375, 0.0}, {5.9, -4.2}, {2.3437, -1.0711}, {-0.5123, 3.7771}};
  std::vector<ObjectSpec> discs;
  World world;
  world.ground = MakeGroundModel(cv::Mat(4, 4, CV_8UC4, cv::Scalar(0, 0, 0, 255)), 1.0, 100.0, 0, 0);
  for (size_t i = 0; i < spots_in_vehicle.size(); ++i) {
    const Eigen::Vector3d p = world_from_vehicle * Eigen::Vector3d(spots_in_vehicle[i].x(), spots_in_vehicle[i].y(), 0.001);
    ObjectSpec o = Sphere(static_cast<int>(i + 1), p, 0.04);
    o.shape = ObjectSpec::Shape::kDisc;
    world.objects.push_back(o);
    world.object_models.push_back(MakeDiscModel(0.04, {1, 1, 1}));
    world.object_models.back().materials[0].unlit = true;
  }
  Renderer renderer(Context(), world, rig, LightingSpec{}, BlackSky());
  const TopView top = renderer.RenderTopView(bev, world_from_vehicle, 0.0, true);
  ASSERT_EQ(top.bgr.cols, 1000);
  ASSERT_EQ(top.bgr.rows, 1000);
  for (const Eigen::Vector2d& spot : spots_in_vehicle) {
    const Eigen::Vector2d expected = bev.PixelFromVehicle(spot);
    const Eigen::Vector2d got = Centroid(top.bgr, expected, 8);
    std::printf("top view spot %.3f %.3f: error %.3f px\n", spot.x(), spot.y(), (got - expected).norm());
    EXPECT_LT((got - expected).norm(), 0.5) << spot.transpose() << ": expected " << expected.transpose() << " got "
                                            << got.transpose();
  }
  // Without objects only the (black) ground remains.
  const TopView ground_only = renderer.RenderTopView(bev, world_from_vehicle, 0.0, false);
  EXPECT_EQ(cv::countNonZero(ground_only.instance_id), 0);
  EXPECT_GT(cv::countNonZero(top.instance_id), 4 * 40);  // four discs of radius 4 px
}

TEST(Renderer, SameScenarioRendersTheSameBytes) {
  const Scenario scenario = LoadScenario(std::string(AVM_SOURCE_DIR) + "/scenes/default.json");
  const double t = scenario.FrameTime(5);
  std::array<CameraImages, 4> a, b;
  {
    const World world = BuildWorld(scenario);
    Renderer renderer(Context(), world, scenario.rig, scenario.lighting, RendererOptions::From(scenario.render));
    a = renderer.RenderRig(scenario.WorldFromVehicleAt(t), t);
  }
  {
    const World world = BuildWorld(scenario);
    Renderer renderer(Context(), world, scenario.rig, scenario.lighting, RendererOptions::From(scenario.render));
    b = renderer.RenderRig(scenario.WorldFromVehicleAt(t), t);
  }
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(cv::norm(a[i].bgr, b[i].bgr, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(a[i].distance_m, b[i].distance_m, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(a[i].instance_id, b[i].instance_id, cv::NORM_INF), 0.0);
  }
  // And the scene is not empty: cones and the crate show up in the id buffers.
  int object_pixels = 0;
  for (const CameraImages& img : a) {
    object_pixels += cv::countNonZero((img.instance_id != kGroundId) & (img.instance_id != kSkyId));
  }
  EXPECT_GT(object_pixels, 1000);
}

}  // namespace
}  // namespace avm::sim
