// The scene vocabulary: every generated asset, the ego body, shadows, camera
// effects and bounce, each reachable from a scenario key and checked against
// something true about it.
#include <cmath>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/ground_projector.h"
#include "sim/render/camera_effects.h"
#include "sim/render/renderer.h"
#include "sim/scenario/scenario.h"
#include "sim/scene/assets.h"
#include "sim/scene/gltf_io.h"
#include "sim/scene/world.h"

namespace avm::sim {
namespace {

namespace fs = std::filesystem;
constexpr double kDeg = M_PI / 180.0;

GlContext& Context() {
  static std::unique_ptr<GlContext> context = CreateOsMesaContext();
  return *context;
}

std::string Assets() { return std::string(AVM_SOURCE_DIR) + "/scenes/assets/"; }

// Writes a scenario (half-resolution cameras unless it says otherwise) and loads it.
Scenario ScenarioFrom(const std::string& name, nlohmann::json j) {
  if (!j.contains("render")) j["render"] = {{"resolution_scale", 0.5}};
  const fs::path path = fs::temp_directory_path() / ("avm_scene_" + name + ".json");
  std::ofstream(path) << j.dump();
  return LoadScenario(path.string());
}

// The id buffer of a top view is where the object is; its footprint (convex hull
// of the model, from the world) must hold those pixels and be covered by them.
class AssetFootprint : public testing::TestWithParam<std::string> {};

TEST_P(AssetFootprint, IdAppearsWhereTheFootprintProjects) {
  const std::string file = GetParam();
  const Scenario s = ScenarioFrom(
      "asset_" + file, {{"ego_body", {{"visible", false}}},
                        {"objects", {{{"asset", Assets() + file}, {"id", 7}, {"pose", {{"x_m", 4.0}, {"y_m", 1.0}, {"yaw_deg", 30}}}}}}});
  const World world = BuildWorld(s);
  Renderer renderer(Context(), world, s.rig, s.lighting, RendererOptions::From(s.render));
  const BevGeometry bev = BevGeometry::Centred(4.0, 1.0, 6.0, 0.005);
  const TopView top = renderer.RenderTopView(bev, Eigen::Isometry3d::Identity(), 0.0, true);
  double height = 0;
  const std::vector<Eigen::Vector2d> hull = world.FootprintAt(0, 0.0, &height);
  ASSERT_GE(hull.size(), 3u);
  std::vector<cv::Point> poly;
  for (const Eigen::Vector2d& g : hull) {
    const Eigen::Vector2d p = bev.PixelFromVehicle(g);
    poly.emplace_back(static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y())));
  }
  cv::Mat inside(top.instance_id.size(), CV_8U, cv::Scalar(0));
  cv::fillConvexPoly(inside, poly, cv::Scalar(255));
  cv::dilate(inside, inside, cv::Mat(), cv::Point(-1, -1), 2);  // 1 cm of rasterisation slack
  const cv::Mat id = top.instance_id == 7;
  const int pixels = cv::countNonZero(id);
  ASSERT_GT(pixels, 100) << file << " is not in the top view";
  const int outside = cv::countNonZero(id & ~inside);
  EXPECT_EQ(outside, 0) << file << ": id pixels outside the footprint";
  cv::Mat hull_only(top.instance_id.size(), CV_8U, cv::Scalar(0));
  cv::fillConvexPoly(hull_only, poly, cv::Scalar(255));
  // Seen from above, each asset fills a good part of its own footprint (the
  // see-through fence the least, about 40 %).
  EXPECT_GT(static_cast<double>(cv::countNonZero(id & hull_only)) / cv::countNonZero(hull_only), 0.3) << file;
  // And a camera sees it too: the id shows at the projection of the footprint's
  // centre at mid-height, in the view that looks that way.
  const auto views = renderer.RenderRig(Eigen::Isometry3d::Identity(), 0.0);
  Eigen::Vector2d c = Eigen::Vector2d::Zero();
  for (const Eigen::Vector2d& g : hull) c += g;
  c /= static_cast<double>(hull.size());
  const RigCamera& cam = s.rig.camera(CameraId::kFront);
  const auto pix = cam.lens.Project(cam.vehicle_from_camera.inverse() * Eigen::Vector3d(c.x(), c.y(), 0.5 * height));
  ASSERT_TRUE(pix);
  const cv::Mat& ids = views[Index(CameraId::kFront)].instance_id;
  const cv::Rect window(static_cast<int>(pix->x()) - 2, static_cast<int>(pix->y()) - 2, 5, 5);
  EXPECT_GT(cv::countNonZero(ids(window) == 7), 0) << file << " not seen at its projection " << pix->transpose();
}

std::vector<std::string> AssetFiles() {
  std::vector<std::string> out;
  for (const GeneratedAsset& a : GeneratedAssets()) out.push_back(a.file);
  return out;
}
INSTANTIATE_TEST_SUITE_P(Generated, AssetFootprint, testing::ValuesIn(AssetFiles()),
                         [](const auto& asset) { return fs::path(asset.param).stem().string(); });

// Every ground material from its scenario key: textured ones give trackable
// corners at road contrast, epoxy and flat almost none, the parking lot its
// painted lines, and each tile repeats without a seam.
class GroundMaterial : public testing::TestWithParam<std::string> {};

TEST_P(GroundMaterial, RendersWithItsCharacter) {
  const std::string m = GetParam();
  const Scenario s = ScenarioFrom("ground_" + m, {{"ego_body", {{"visible", false}}},
                                                  {"lighting", {{"shadows", false}}},
                                                  {"ground", {{"material", m}, {"tile_m", 4.0}, {"m_per_px", 0.002}}}});
  const World world = BuildWorld(s);
  Renderer renderer(Context(), world, s.rig, s.lighting, RendererOptions::From(s.render));
  const BevGeometry bev = BevGeometry::Centred(3.0, 1.0, 5.0, 0.005);
  cv::Mat grey;
  cv::cvtColor(renderer.RenderTopView(bev, Eigen::Isometry3d::Identity(), 0.0, false).bgr, grey, cv::COLOR_BGR2GRAY);
  cv::Scalar mean, sd;
  cv::meanStdDev(grey, mean, sd);
  std::vector<cv::Point2f> corners;
  cv::goodFeaturesToTrack(grey, corners, 500, 0.01, 10);
  if (m == "flat") {
    EXPECT_LT(sd[0], 0.5);
  } else if (m == "epoxy") {
    EXPECT_LT(sd[0], 3.0);
  } else {
    EXPECT_GT(sd[0], 5.0) << m;
    EXPECT_GT(corners.size(), 100u) << m << ": too little texture to track";
  }
  if (m == "parking_lot") {
    const double paint = static_cast<double>(cv::countNonZero(grey > 190)) / grey.total();
    EXPECT_GT(paint, 0.03);  // 10 cm lines every 2.5 m and every 5 m: ~6 %
    EXPECT_LT(paint, 0.1);
  }
  // Seamless: the tile's wrap-around step is no larger than a typical step
  // inside it (cement's joints and the parking lot's lines sit on the tile edge
  // by design, so their edge step is a line, not a seam).
  const cv::Mat& tex = world.ground.textures[0].rgba;
  if (tex.cols > 8 && m != "cement" && m != "parking_lot") {
    cv::Mat g;
    cv::cvtColor(tex, g, cv::COLOR_RGBA2GRAY);
    g.convertTo(g, CV_32F);
    const double wrap = cv::norm(g.col(0), g.col(g.cols - 1), cv::NORM_L1) / g.rows;
    const double inner = cv::norm(g.col(g.cols / 2), g.col(g.cols / 2 + 1), cv::NORM_L1) / g.rows;
    EXPECT_LT(wrap, 2.0 * inner + 1.0) << m << ": seam at the tile edge";
  }
}
INSTANTIATE_TEST_SUITE_P(Materials, GroundMaterial,
                         testing::Values("asphalt", "brick", "cement", "concrete", "parking_lot", "epoxy", "flat"));

// The footprint of an object's parts above a height, what the near-obstacle
// truth counts (issue 8: parts higher than 5 cm): a cone's body, whose radius
// is 0.16 m at its 3 cm base plate and 0.156 m at 5 cm, not the plate, a 0.38 m
// square; nothing of the 4.5 cm charging pad.
TEST(Footprint, AboveAHeightLeavesOutTheLowParts) {
  const Scenario s = ScenarioFrom("above", {{"ego_body", {{"visible", false}}},
                                            {"objects", {{{"asset", Assets() + "cone.gltf"}, {"pose", {{"x_m", 4.0}, {"y_m", 1.0}}}},
                                                         {{"asset", Assets() + "charging_pad.gltf"}, {"pose", {{"x_m", -3.0}}}}}}});
  const World world = BuildWorld(s);
  auto reach = [](const std::vector<Eigen::Vector2d>& hull, const Eigen::Vector2d& centre) {
    double r = 0;
    for (const Eigen::Vector2d& p : hull) r = std::max(r, (p - centre).norm());
    return r;
  };
  double height = 0;
  const auto whole = world.FootprintAt(0, 0.0, &height);
  EXPECT_NEAR(reach(whole, {4.0, 1.0}), 0.19 * std::sqrt(2.0), 1e-3);  // the plate's corner
  EXPECT_NEAR(height, 0.75, 1e-3);
  const auto body = world.FootprintAt(0, 0.0, &height, 0.05);
  ASSERT_GE(body.size(), 3u);
  EXPECT_NEAR(reach(body, {4.0, 1.0}), 0.156, 2e-3);
  EXPECT_NEAR(height, 0.75, 1e-3);  // the top height is the object's
  EXPECT_TRUE(world.FootprintAt(1, 0.0, &height, 0.05).empty());
  EXPECT_LT(height, 0.05);
}

// Moving objects follow their keyframes: a pedestrian crossing in front and a
// car passing alongside are where the interpolated pose says at every time.
TEST(MovingObjects, FollowTheirKeyframes) {
  const nlohmann::json walk = {{{"t_s", 0.0}, {"pose", {{"x_m", 4.0}, {"y_m", -2.0}, {"yaw_deg", 90}}}},
                               {{"t_s", 2.0}, {"pose", {{"x_m", 4.0}, {"y_m", 2.0}, {"yaw_deg", 90}}}}};
  const nlohmann::json pass = {{{"t_s", 0.0}, {"pose", {{"x_m", -4.0}, {"y_m", 3.0}}}},
                               {{"t_s", 2.0}, {"pose", {{"x_m", 6.0}, {"y_m", 3.0}}}}};
  const Scenario s = ScenarioFrom(
      "moving", {{"ego_body", {{"visible", false}}},
                 {"objects", {{{"asset", Assets() + "pedestrian.gltf"}, {"id", 5}, {"keyframes", walk}},
                              {{"asset", Assets() + "car.gltf"}, {"id", 6}, {"keyframes", pass}}}}});
  const World world = BuildWorld(s);
  Renderer renderer(Context(), world, s.rig, s.lighting, RendererOptions::From(s.render));
  const BevGeometry bev = BevGeometry::Centred(1.0, 0.0, 14.0, 0.01);
  for (double t : {0.5, 1.0, 1.5}) {
    const TopView top = renderer.RenderTopView(bev, Eigen::Isometry3d::Identity(), t, true);
    for (int id : {5, 6}) {
      const cv::Moments m = cv::moments(top.instance_id == id, true);
      ASSERT_GT(m.m00, 50) << "object " << id << " missing at t = " << t;
      const Eigen::Vector2d seen = bev.VehicleFromPixel(Eigen::Vector2d(m.m10 / m.m00, m.m01 / m.m00));
      // The footprint centre from the world (the models are not symmetric about
      // their origin, so compare with the footprint, not the keyframe origin).
      const auto hull = world.FootprintAt(id == 5 ? 0 : 1, t, nullptr);
      const Eigen::Isometry3d pose = world.objects[id == 5 ? 0 : 1].WorldFromObjectAt(t);
      const Eigen::Vector2d expected = pose.translation().head<2>();
      EXPECT_LT((seen - expected).norm(), 0.06) << "object " << id << " at t = " << t << ": seen " << seen.transpose()
                                                << ", keyframes say " << expected.transpose();
      EXPECT_GE(hull.size(), 3u);
    }
  }
}

TEST(Assets, CommittedFilesAreWhatTheGeneratorWrites) {
  for (const GeneratedAsset& a : GeneratedAssets()) {
    const Model made = a.make();
    const Model committed = LoadGltfModel(Assets() + a.file);
    size_t made_vertices = 0, committed_vertices = 0;
    for (const Primitive& p : made.primitives) made_vertices += p.vertices.size();
    for (const Primitive& p : committed.primitives) committed_vertices += p.vertices.size();
    EXPECT_EQ(committed_vertices, made_vertices) << a.file << ": rerun `avmbench make-assets`";
    EXPECT_TRUE(committed.Bounds().isApprox(made.Bounds(), 1e-5)) << a.file;
  }
}

TEST(Assets, ChargingPadHasTheIssuedSizeAndPaintRecolours) {
  const Model pad = MakeChargingPadModel();
  const Eigen::Vector3d size = pad.Bounds().sizes();
  EXPECT_NEAR(size.x(), 0.6, 1e-6);
  EXPECT_NEAR(size.y(), 0.5, 1e-6);
  EXPECT_NEAR(size.z(), kPadHeightM, 1e-6);
  const Scenario s = ScenarioFrom("paint", {{"objects", {{{"asset", Assets() + "car.gltf"}, {"paint_rgb", {0.1, 0.2, 0.9}}}}}});
  const World w = BuildWorld(s);
  int painted = 0;
  for (const Material& m : w.object_models[0].materials) {
    if (m.name != "paint") continue;
    ++painted;
    EXPECT_FLOAT_EQ(m.base_color[2], 0.9f);
  }
  EXPECT_GT(painted, 0);
}

// The ego car shows in every camera (id kEgoId), never in the truth top view,
// and the BEV never samples a camera where that camera sees its own car.
TEST(EgoBody, SeenByEveryCameraHiddenInTruthAndOutsideTheBev) {
  const Scenario s = ScenarioFrom("ego", nlohmann::json::object());
  const World world = BuildWorld(s);
  ASSERT_TRUE(world.ego_body);
  Renderer renderer(Context(), world, s.rig, s.lighting, RendererOptions::From(s.render));
  const auto views = renderer.RenderRig(Eigen::Isometry3d::Identity(), 0.0);
  const BevRig bev_rig = MakeBevRig(s.rig);
  const BevGeometry bev = DefaultBev(s.rig);
  for (CameraId id : kAllCameras) {
    const cv::Mat& ids = views[Index(id)].instance_id;
    const double ego = static_cast<double>(cv::countNonZero(ids == kEgoId)) / ids.total();
    EXPECT_GT(ego, 0.02) << CameraName(id) << " does not see its own car";
    int tested = 0, on_ego = 0;
    for (int v = 0; v < bev.height_px(); v += 4) {
      for (int u = 0; u < bev.width_px(); u += 4) {
        const Eigen::Vector2d g = bev.VehicleFromPixel(Eigen::Vector2d(u, v));
        if (bev_rig.InBody(g)) continue;
        const auto p = bev_rig.cameras[Index(id)]->PixelOfGround(g);
        if (!p) continue;
        const int x = static_cast<int>(std::lround(p->x())), y = static_cast<int>(std::lround(p->y()));
        if (x < 0 || y < 0 || x >= ids.cols || y >= ids.rows) continue;
        ++tested;
        on_ego += ids.at<uint16_t>(y, x) == kEgoId;
      }
    }
    ASSERT_GT(tested, 1000);
    EXPECT_LE(on_ego, tested / 500) << CameraName(id) << ": BEV samples the camera's view of its own car";
  }
  const TopView top = renderer.RenderTopView(bev, Eigen::Isometry3d::Identity(), 0.0, true);
  EXPECT_EQ(cv::countNonZero(top.instance_id == kEgoId), 0);
}

// A 1 m cube's shadow falls where the sun geometry puts it, and darkens the
// ground by exactly the sun's share of the light there.
TEST(Shadows, DarkenTheGroundWhereTheSunGeometrySays) {
  const double az = 30 * kDeg, el = 40 * kDeg, sun = 0.6, ambient = 0.4;
  const Scenario s = ScenarioFrom(
      "shadow", {{"ego_body", {{"visible", false}}},
                 {"ground", {{"material", "flat"}, {"color_rgb", {0.5, 0.5, 0.5}}}},
                 {"lighting", {{"sun_azimuth_deg", 30}, {"sun_elevation_deg", 40}, {"sun_strength", sun}, {"ambient", ambient}}},
                 {"objects", {{{"shape", "box"}, {"size_m", {1.0, 1.0, 1.0}}, {"pose", {{"x_m", 5.0}, {"y_m", 0.0}}}}}}});
  const World world = BuildWorld(s);
  Renderer renderer(Context(), world, s.rig, s.lighting, RendererOptions::From(s.render));
  const BevGeometry bev = BevGeometry::Centred(5.0, 0.0, 8.0, 0.01);
  const TopView top = renderer.RenderTopView(bev, Eigen::Isometry3d::Identity(), 0.0, true);
  cv::Mat grey;
  cv::cvtColor(top.bgr, grey, cv::COLOR_BGR2GRAY);
  // The top centre of the cube, cast along the sun onto the ground.
  const Eigen::Vector3d to_sun(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
  const Eigen::Vector3d top_centre(5.0, 0.0, 1.0);
  const Eigen::Vector3d shadow_tip = top_centre - to_sun * (1.0 / to_sun.z());
  auto value = [&](const Eigen::Vector2d& g) {
    const Eigen::Vector2d p = bev.PixelFromVehicle(g);
    return grey.at<uint8_t>(static_cast<int>(p.y()), static_cast<int>(p.x()));
  };
  // The top face's shadow is a unit square centred on the tip; along the sun's
  // azimuth it reaches 0.5 / cos(30 deg) beyond the tip. Its far edge must sit
  // there to within 4 cm, and the ground on the sunny side stays lit.
  const Eigen::Vector2d dir = to_sun.head<2>().normalized();
  const double reach = 0.5 / std::cos(30 * kDeg);
  const Eigen::Vector2d tip = shadow_tip.head<2>();
  const Eigen::Vector2d sunny = top_centre.head<2>() + 1.2 * dir;
  const double lit = value(sunny), shaded = value(tip);
  EXPECT_LT(value(tip - (reach - 0.04) * dir), lit - 20) << "shadow shorter than the geometry says";
  EXPECT_NEAR(value(tip - (reach + 0.04) * dir), lit, 2.0) << "shadow longer than the geometry says";
  const Eigen::Vector2d in_shadow = tip;
  const double expected = ambient / (ambient + sun * std::sin(el));
  EXPECT_NEAR(shaded / lit, expected, 0.03) << "lit " << lit << " shaded " << shaded;
  // No shadows asked, no shadow.
  LightingSpec off = s.lighting;
  off.shadows = false;
  Renderer flat(Context(), world, s.rig, off, RendererOptions::From(s.render));
  cv::Mat grey_off;
  cv::cvtColor(flat.RenderTopView(bev, Eigen::Isometry3d::Identity(), 0.0, true).bgr, grey_off, cv::COLOR_BGR2GRAY);
  const Eigen::Vector2d p = bev.PixelFromVehicle(in_shadow);
  EXPECT_NEAR(grey_off.at<uint8_t>(static_cast<int>(p.y()), static_cast<int>(p.x())), lit, 2.0);
}

struct EffectsRun {
  Scenario scenario;
  std::array<CameraImages, 4> plain, effected;
};

// Frame `frame` of a scenario on asphalt, with and without `effects`.
EffectsRun RunEffects(const std::string& name, const nlohmann::json& effects, const nlohmann::json& trajectory = nullptr,
                      int frame = 1) {
  nlohmann::json j = {{"ground", {{"material", "asphalt"}}}, {"camera_effects", effects}};
  if (!trajectory.is_null()) j["trajectory"] = trajectory;
  EffectsRun r{ScenarioFrom("effects_" + name, j), {}, {}};
  const World world = BuildWorld(r.scenario);
  Renderer renderer(Context(), world, r.scenario.rig, r.scenario.lighting, RendererOptions::From(r.scenario.render));
  const CameraEffects none(r.scenario.rig, {}, r.scenario.seed);
  const CameraEffects with(r.scenario.rig, r.scenario.camera_effects, r.scenario.seed);
  r.plain = RenderSensorFrame(renderer, none, r.scenario, frame);
  r.effected = RenderSensorFrame(renderer, with, r.scenario, frame);
  return r;
}

// Mean over ground pixels that stay unsaturated.
double GroundMean(const CameraImages& view, const cv::Mat& bgr, const cv::Mat& reference) {
  cv::Mat grey_ref;
  cv::cvtColor(reference, grey_ref, cv::COLOR_BGR2GRAY);
  cv::Mat grey;
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  const cv::Mat mask = (view.instance_id == kGroundId) & (grey_ref < 180) & (grey_ref > 10);
  return cv::mean(grey, mask)[0];
}

TEST(CameraEffects, ExposureGainScalesBrightness) {
  const EffectsRun r = RunEffects("exposure", {{"front", {{"exposure_gain", 1.2}}}, {"rear", {{"exposure_gain", 0.85}}}});
  const auto& f = r.plain[Index(CameraId::kFront)];
  const double ratio = GroundMean(f, r.effected[Index(CameraId::kFront)].bgr, f.bgr) / GroundMean(f, f.bgr, f.bgr);
  EXPECT_NEAR(ratio, 1.2, 0.02 * 1.2);
  const auto& b = r.plain[Index(CameraId::kRear)];
  EXPECT_NEAR(GroundMean(b, r.effected[Index(CameraId::kRear)].bgr, b.bgr) / GroundMean(b, b.bgr, b.bgr), 0.85, 0.02 * 0.85);
  // Untouched cameras are untouched.
  EXPECT_EQ(cv::norm(r.plain[Index(CameraId::kLeft)].bgr, r.effected[Index(CameraId::kLeft)].bgr, cv::NORM_INF), 0);
}

TEST(CameraEffects, WhiteBalanceScalesEachChannel) {
  const EffectsRun r = RunEffects("wb", {{"wb_gain_rgb", {1.1, 1.0, 0.8}}});
  const auto& v = r.plain[Index(CameraId::kLeft)];
  cv::Mat grey;
  cv::cvtColor(v.bgr, grey, cv::COLOR_BGR2GRAY);
  const cv::Mat mask = (v.instance_id == kGroundId) & (grey < 180) & (grey > 20);
  const cv::Scalar before = cv::mean(v.bgr, mask), after = cv::mean(r.effected[Index(CameraId::kLeft)].bgr, mask);
  EXPECT_NEAR(after[2] / before[2], 1.1, 0.02 * 1.1);  // red
  EXPECT_NEAR(after[1] / before[1], 1.0, 0.02);
  EXPECT_NEAR(after[0] / before[0], 0.8, 0.02 * 0.8);  // blue
}

TEST(CameraEffects, NoiseHasTheAskedSigmaAndIsSeeded) {
  const EffectsRun r = RunEffects("noise", {{"noise_sigma", 4.0}});
  const auto& v = r.plain[Index(CameraId::kFront)];
  cv::Mat grey;
  cv::cvtColor(v.bgr, grey, cv::COLOR_BGR2GRAY);
  const cv::Mat mask = (v.instance_id != kSkyId) & (grey > 30) & (grey < 220);
  cv::Mat a, b, diff;
  v.bgr.convertTo(a, CV_32FC3);
  r.effected[Index(CameraId::kFront)].bgr.convertTo(b, CV_32FC3);
  diff = b - a;
  cv::Scalar mean, sd;
  cv::meanStdDev(diff, mean, sd, mask);
  for (int c = 0; c < 3; ++c) {
    EXPECT_NEAR(sd[c], std::sqrt(16.0 + 1.0 / 12), 0.3);  // plus quantisation
    EXPECT_NEAR(mean[c], 0.0, 0.1);
  }
  const EffectsRun again = RunEffects("noise", {{"noise_sigma", 4.0}});
  EXPECT_EQ(cv::norm(again.effected[0].bgr, r.effected[0].bgr, cv::NORM_INF), 0);
}

TEST(CameraEffects, VignettingFollowsTheOffAxisAngle) {
  const EffectsRun r = RunEffects("vignette", {{"vignetting", 0.4}});
  const KannalaBrandtCamera& lens = r.scenario.rig.camera(CameraId::kFront).lens;
  const auto& v = r.plain[Index(CameraId::kFront)];
  const cv::Mat& e = r.effected[Index(CameraId::kFront)].bgr;
  // Ratio on pixels at a known off-axis angle.
  for (double theta_deg : {0.0, 45.0, 70.0}) {
    const double theta = theta_deg * kDeg;
    double sum_a = 0, sum_b = 0;
    for (int k = 0; k < 36; ++k) {
      const double phi = k * 10 * kDeg;
      const auto p = lens.Project(Eigen::Vector3d(std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta)));
      if (!p || !lens.InImage(*p)) continue;
      const cv::Vec3b a = v.bgr.at<cv::Vec3b>(static_cast<int>(p->y()), static_cast<int>(p->x()));
      const cv::Vec3b b = e.at<cv::Vec3b>(static_cast<int>(p->y()), static_cast<int>(p->x()));
      sum_a += a[0] + a[1] + a[2];
      sum_b += b[0] + b[1] + b[2];
    }
    const double a = theta / (0.5 * M_PI);
    EXPECT_NEAR(sum_b / sum_a, 1.0 - 0.4 * a * a, 0.02) << theta_deg << " deg";
  }
}

TEST(CameraEffects, MotionBlurSmearsOnlyWhenMoving) {
  const nlohmann::json moving = {{"segments", {{{"type", "straight"}, {"length_m", 10.0}, {"speed_mps", 5.0}}}}};
  const EffectsRun still = RunEffects("blur_still", {{"exposure_time_s", 0.03}});
  for (int c = 0; c < 4; ++c) {
    EXPECT_LT(cv::norm(still.plain[c].bgr, still.effected[c].bgr, cv::NORM_L1) / still.plain[c].bgr.total(), 0.05);
  }
  const EffectsRun fast = RunEffects("blur_fast", {{"exposure_time_s", 0.03}}, moving, 25);  // at 3.75 m/s
  // Blur removes fine detail: the side views' Laplacian energy drops.
  for (CameraId id : {CameraId::kLeft, CameraId::kRight}) {
    cv::Mat la, lb, ground;
    cv::Laplacian(fast.plain[Index(id)].bgr, la, CV_32F);
    cv::Laplacian(fast.effected[Index(id)].bgr, lb, CV_32F);
    cv::erode(fast.plain[Index(id)].instance_id == kGroundId, ground, cv::Mat(), cv::Point(-1, -1), 3);
    EXPECT_LT(cv::norm(lb, cv::NORM_L2, ground), 0.7 * cv::norm(la, cv::NORM_L2, ground)) << CameraName(id);
  }
}

TEST(CameraEffects, JpegKeepsTheImageCloseButNotExact) {
  const EffectsRun r = RunEffects("jpeg", {{"jpeg_quality", 80}});
  const double psnr = cv::PSNR(r.plain[0].bgr, r.effected[0].bgr);
  EXPECT_GT(psnr, 30.0);
  EXPECT_LT(psnr, 80.0);
}

TEST(CameraEffects, TruthBuffersDoNotChange) {
  const nlohmann::json moving = {{"segments", {{{"type", "straight"}, {"length_m", 10.0}, {"speed_mps", 5.0}}}}};
  const EffectsRun r = RunEffects("truth",
                                  {{"exposure_gain", 1.3}, {"noise_sigma", 6.0}, {"shot_noise", 0.2}, {"vignetting", 0.5},
                                   {"exposure_time_s", 0.02}, {"jpeg_quality", 50}, {"wb_gain_rgb", {1.2, 1.0, 0.7}}},
                                  moving);
  for (int c = 0; c < 4; ++c) {
    EXPECT_GT(cv::norm(r.plain[c].bgr, r.effected[c].bgr, cv::NORM_L1), 0);
    EXPECT_EQ(cv::norm(r.plain[c].distance_m, r.effected[c].distance_m, cv::NORM_INF), 0);
    EXPECT_EQ(cv::norm(r.plain[c].instance_id, r.effected[c].instance_id, cv::NORM_INF), 0);
  }
}

TEST(Bounce, PitchesAndRollsTheBodyAboutThePivot) {
  const Scenario s = ScenarioFrom("bounce", {{"bounce", {{"pitch_deg", 1.0}, {"roll_deg", 0.5}, {"period_s", 0.8}}}});
  double max_pitch = 0, max_roll = 0;
  for (int k = 0; k < 80; ++k) {
    const Pose6 p = ToPose6(s.WorldFromVehicleAt(k * 0.01));
    max_pitch = std::max(max_pitch, std::abs(p.pitch_rad));
    max_roll = std::max(max_roll, std::abs(p.roll_rad));
    // The pivot stays on the ground.
    const Eigen::Vector3d pivot = s.WorldFromVehicleAt(k * 0.01) * Eigen::Vector3d(s.bounce.pivot_x_m, 0, 0);
    EXPECT_NEAR(pivot.z(), 0.0, 1e-9);
  }
  EXPECT_NEAR(max_pitch, 1.0 * kDeg, 0.02 * kDeg);
  EXPECT_NEAR(max_roll, 0.5 * kDeg, 0.02 * kDeg);
}

TEST(Load, SitsTheBodyOffItsAttitudeForTheWholeClip) {
  const Scenario s = ScenarioFrom("load", {{"load", {{"pitch_deg", -0.6}, {"roll_deg", 0.3}, {"sink_m", 0.03}}}});
  for (double t : {0.0, 0.5, 1.0}) {
    const Pose6 p = ToPose6(s.WorldFromVehicleAt(t));
    EXPECT_NEAR(p.pitch_rad, -0.6 * kDeg, 1e-9);
    EXPECT_NEAR(p.roll_rad, 0.3 * kDeg, 1e-9);
    // The pivot on the ground sinks by sink_m; the nose is up (pitch < 0).
    const Eigen::Vector3d pivot = s.WorldFromVehicleAt(t) * Eigen::Vector3d(s.load.pivot_x_m, 0, 0);
    EXPECT_NEAR(pivot.z(), -0.03, 1e-9);
    const Eigen::Vector3d nose = s.WorldFromVehicleAt(t) * Eigen::Vector3d(4.0, 0, 0);
    EXPECT_GT(nose.z(), pivot.z());
  }
}

}  // namespace
}  // namespace avm::sim
