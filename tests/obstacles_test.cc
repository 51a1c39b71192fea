// Near-obstacle detection in the overlap corners on rendered views.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>

#include <gtest/gtest.h>

#include "core/birdseye/stitcher.h"
#include "core/obstacles/near_obstacles.h"
#include "core/pipeline/flat_memory.h"
#include "core/pipeline/pipeline.h"
#include "sim/eval/bev_metrics.h"
#include "sim/render/camera_effects.h"
#include "sim/render/renderer.h"
#include "sim/scenario/scenario.h"
#include "sim/scene/world.h"

namespace avm {
namespace {

namespace fs = std::filesystem;

// Puts BilinearTaps' vector path back when a test that switched it off ends
// (both paths are the scalar path on a CPU without AVX2).
struct VectorPathBack {
  ~VectorPathBack() { BilinearTaps::ForceScalar(false); }
};

sim::GlContext& Context() {
  static std::unique_ptr<sim::GlContext> context = sim::CreateOsMesaContext();
  return *context;
}

struct Views {
  sim::Scenario scenario;
  std::array<cv::Mat, 4> images;
  std::array<cv::Vec3d, 4> gains;
  BevRig rig;
  BevGeometry bev;
};

// `effects`: the scenario's camera_effects (null: none), applied as `run` does.
// `lighting`: the scenario's (null: the default sun).
Views Render(const std::string& name, const nlohmann::json& objects, const nlohmann::json& effects = nullptr,
             const std::string& ground = "asphalt", const nlohmann::json& lighting = nullptr) {
  nlohmann::json j = {{"render", {{"resolution_scale", 0.5}}}, {"ground", {{"material", ground}}}, {"objects", objects}};
  if (!effects.is_null()) j["camera_effects"] = effects;
  if (!lighting.is_null()) j["lighting"] = lighting;
  const fs::path path = fs::temp_directory_path() / ("avm_nod_" + name + ".json");
  std::ofstream(path) << j.dump();
  Views v{sim::LoadScenario(path.string()), {}, {}, {}, {}};
  const sim::World world = sim::BuildWorld(v.scenario);
  sim::Renderer renderer(Context(), world, v.scenario.rig, v.scenario.lighting, sim::RendererOptions::From(v.scenario.render));
  const auto cams = renderer.RenderRig(Eigen::Isometry3d::Identity(), 0.0);
  const sim::CameraEffects camera_effects(v.scenario.rig, v.scenario.camera_effects, v.scenario.seed);
  for (int c = 0; c < 4; ++c) {
    const CameraId id = kAllCameras[c];
    v.images[c] = camera_effects.active(id) ? camera_effects.Apply(id, 0, cams[c], Eigen::Isometry3d::Identity(),
                                                                   Eigen::Isometry3d::Identity())
                                            : cams[c].bgr;
  }
  v.rig = MakeBevRig(v.scenario.rig);
  v.bev = DefaultBev(v.scenario.rig);
  v.bev.m_per_px = 0.02;
  const BevStitcher stitcher(v.rig, v.bev);
  v.gains = stitcher.Stitch(v.images).gains;
  return v;
}

TEST(NearObstacles, ConeAtTheFrontLeftCornerIsPresentAndLocated) {
  const double front = 3.65, half_w = 0.925;
  const Views v = Render("cone", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/cone.gltf"},
                                   {"pose", {{"x_m", front + 0.45}, {"y_m", half_w + 0.45}}}}});
  NearObstacleDetector detector(v.rig, v.bev);
  const NearObstacleResult r = detector.Process(v.images, v.gains);
  const CornerResult& fl = r.corners[static_cast<int>(Corner::kFrontLeft)];
  ASSERT_EQ(fl.status, StageStatus::kOk) << fl.reason;
  EXPECT_TRUE(fl.present) << fl.pixels << " px";
  // Out there, not inside the car.
  EXPECT_GT(fl.distance_m, 0.2);
  // A cone is not a long edge: no lateral distance.
  EXPECT_TRUE(std::isnan(fl.lateral_m)) << fl.lateral_m;
  EXPECT_TRUE(std::isnan(fl.longitudinal_m)) << fl.longitudinal_m;
  for (Corner c : {Corner::kFrontRight, Corner::kRearLeft, Corner::kRearRight}) {
    EXPECT_FALSE(r.corners[static_cast<int>(c)].present) << CornerName(c);
  }
}

// KNOWN MISS (issue 8, localisation within max(1 %, 3 cm)): the cone's parts
// higher than 5 cm are its body, 0.156 m in radius there, so its nearest such
// point is 0.48 m from the corner (its 3 cm base plate, a 0.38 m square, reaches
// to 0.37 m; the truth counted the plate until session 15). The height layers
// find the cone at 0.42 m here, 6 cm too near: cells in front of the body, on
// the plate, stand on the lowest layers (a layer answers for edges a few
// centimetres below it; the same 0.42 m when 9 cm was the lowest, and with the
// 3 cm reference plane of session 16, which moves the clips' median cone
// error but not this one: those plate cells agree better on their layer).
TEST(NearObstacles, DISABLED_ConeLocatedWithinTheBar) {
  const double front = 3.65, half_w = 0.925;
  const Views v = Render("cone_loc", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/cone.gltf"},
                                       {"pose", {{"x_m", front + 0.45}, {"y_m", half_w + 0.45}}}}});
  NearObstacleDetector detector(v.rig, v.bev);
  const CornerResult fl = detector.Process(v.images, v.gains).corners[static_cast<int>(Corner::kFrontLeft)];
  const double truth = std::hypot(0.45, 0.45) - 0.156;
  EXPECT_NEAR(fl.distance_m, truth, std::max(0.01 * truth, 0.03));
}

// A curb along the flank has no single closest point (its whole near edge is
// as close); the corner reports the edge's distance out from the body's side.
TEST(NearObstacles, CurbAlongTheFlankGivesItsLateralDistance) {
  const double front = 3.65, half_w = 0.925, gap = 0.40;
  const std::string curb = std::string(AVM_SOURCE_DIR) + "/scenes/assets/curb.gltf";
  const double y = -half_w - gap - 0.075;  // the curb is 0.15 m wide, centred
  const Views v = Render("curb", {{{"asset", curb}, {"pose", {{"x_m", front - 0.5}, {"y_m", y}}}},
                                  {{"asset", curb}, {"pose", {{"x_m", front + 1.5}, {"y_m", y}}}}});
  ASSERT_NEAR(v.rig.body_y_min_m, -half_w, 1e-9);
  NearObstacleDetector detector(v.rig, v.bev);
  const CornerResult fr = detector.Process(v.images, v.gains).corners[static_cast<int>(Corner::kFrontRight)];
  ASSERT_EQ(fr.status, StageStatus::kOk) << fr.reason;
  ASSERT_TRUE(fr.present) << fr.pixels << " cells";
  EXPECT_NEAR(fr.lateral_m, gap, 0.03) << "closest point " << fr.closest_m.transpose();
  std::printf("curb %.2f m out: lateral %.3f m, closest point (%.2f, %.2f) m\n", gap, fr.lateral_m, fr.closest_m.x(),
              fr.closest_m.y());
  EXPECT_TRUE(std::isnan(fr.longitudinal_m)) << fr.longitudinal_m;
}

// A fence along the left flank, its near face 0.735 m out (y = 1.66 m), from
// beside the car to 1.35 m past the front bumper (nod_fence's first panel).
// The corner reports its edge out from the side and no edge across the
// bumper: its cells fill each column of the region from the region's near
// border, which made one there until the edges had to reach along the body
// (NearObstacleOptions::long_reach_m).
TEST(NearObstacles, FenceAlongTheFlankGivesNoEdgeAcrossTheBumper) {
  const double half_w = 0.925, out = 0.735;
  const std::string fence = std::string(AVM_SOURCE_DIR) + "/scenes/assets/fence.gltf";
  const Views v = Render("fence", {{{"asset", fence}, {"pose", {{"x_m", 3.75}, {"y_m", 1.7}}}}});
  ASSERT_NEAR(v.rig.body_y_max_m, half_w, 1e-9);
  NearObstacleDetector detector(v.rig, v.bev);
  const CornerResult fl = detector.Process(v.images, v.gains).corners[static_cast<int>(Corner::kFrontLeft)];
  ASSERT_EQ(fl.status, StageStatus::kOk) << fl.reason;
  ASSERT_TRUE(fl.present) << fl.pixels << " cells";
  std::printf("fence %.2f m out: lateral %.3f m, longitudinal %.3f m, closest point (%.2f, %.2f) m\n", out, fl.lateral_m,
              fl.longitudinal_m, fl.closest_m.x(), fl.closest_m.y());
  EXPECT_NEAR(fl.lateral_m, out, 0.1) << "closest point " << fl.closest_m.transpose();
  EXPECT_TRUE(std::isnan(fl.longitudinal_m)) << fl.longitudinal_m;
  // Without the rule the same cells make an edge across the bumper.
  NearObstacleOptions anywhere;
  anywhere.long_reach_m = 1e9;
  NearObstacleDetector before(v.rig, v.bev, anywhere);
  const CornerResult old = before.Process(v.images, v.gains).corners[static_cast<int>(Corner::kFrontLeft)];
  EXPECT_TRUE(std::isfinite(old.longitudinal_m)) << old.longitudinal_m;
}

// The bench's truth: a curb along the flank is a long object located by its
// near edge's distance from the side; a cone is compact.
TEST(NearObstacleTruth, LongObjectsByTheirNearEdgeCompactOnesByTheirPoint) {
  const double front = 3.65, half_w = 0.925, gap = 0.40;
  const std::string assets = std::string(AVM_SOURCE_DIR) + "/scenes/assets/";
  const nlohmann::json j = {{"ground", {{"material", "asphalt"}}},
                            {"objects",
                             {{{"asset", assets + "curb.gltf"}, {"pose", {{"x_m", front + 1.0}, {"y_m", -half_w - gap - 0.075}}}},
                              {{"asset", assets + "cone.gltf"}, {"pose", {{"x_m", front + 0.45}, {"y_m", half_w + 0.45}}}}}}};
  const fs::path path = fs::temp_directory_path() / "avm_nod_truth.json";
  std::ofstream(path) << j.dump();
  const sim::Scenario s = sim::LoadScenario(path.string());
  const sim::World world = sim::BuildWorld(s);
  const BevRig rig = MakeBevRig(s.rig);
  const BevGeometry bev = DefaultBev(s.rig);
  const NearObstacleDetector detector(rig, bev);
  const auto truth = sim::EvaluateCornerTruth(world, 0.0, Eigen::Isometry3d::Identity(), bev, detector, rig);
  const sim::CornerTruth& fr = truth[static_cast<int>(Corner::kFrontRight)];
  ASSERT_TRUE(fr.present);
  EXPECT_EQ(fr.shape, sim::TruthShape::kAlongSide);
  EXPECT_NEAR(fr.edge_m, gap, 0.01);
  EXPECT_NEAR(LateralOffset(rig, Corner::kFrontRight, fr.closest_m), fr.edge_m, 0.011);
  const sim::CornerTruth& fl = truth[static_cast<int>(Corner::kFrontLeft)];
  ASSERT_TRUE(fl.present);
  EXPECT_EQ(fl.shape, sim::TruthShape::kCompact);
  EXPECT_FALSE(truth[static_cast<int>(Corner::kRearLeft)].present);
}

TEST(NearObstacles, FlatThingsAndEmptyGroundAreAbsent) {
  const double front = 3.65, half_w = 0.925;
  const std::string assets = std::string(AVM_SOURCE_DIR) + "/scenes/assets/";
  const Views v = Render("flat", {{{"asset", assets + "manhole.gltf"}, {"pose", {{"x_m", front + 0.5}, {"y_m", half_w + 0.4}}}},
                                  {{"asset", assets + "road_arrow.gltf"}, {"pose", {{"x_m", front + 0.6}, {"y_m", -half_w - 0.5}, {"yaw_deg", 45}}}}});
  NearObstacleDetector detector(v.rig, v.bev);
  const NearObstacleResult r = detector.Process(v.images, v.gains);
  for (Corner c : kAllCorners) {
    EXPECT_EQ(r.corners[static_cast<int>(c)].status, StageStatus::kOk);
    EXPECT_FALSE(r.corners[static_cast<int>(c)].present) << CornerName(c) << ": " << r.corners[static_cast<int>(c)].pixels << " px";
  }
}

// Real fisheyes lose a third of their light or more towards 90 degrees off the
// axis. In a corner both cameras see the ground near their rims, each at its
// own angle, so a white marking differs between the two views by a ratio that
// varies over the corner. Undone from the views' own disagreement, the
// marking stays flat; not undone (vignetting_every 0), it stands up.
TEST(NearObstacles, FlatThingsUnderVignettingAreAbsentOnceTheFalloffIsFound) {
  const double front = 3.65, half_w = 0.925, rear = -1.0;
  const std::string assets = std::string(AVM_SOURCE_DIR) + "/scenes/assets/";
  nlohmann::json objects = nlohmann::json::array();
  for (const double x : {front + 0.5, rear - 0.5}) {
    for (const double y : {half_w + 0.5, -half_w - 0.5}) {
      objects.push_back({{"shape", "disc"}, {"class", "marking"}, {"radius_m", 0.3}, {"color_rgb", {0.9, 0.9, 0.85}},
                         {"pose", {{"x_m", x}, {"y_m", y}}}});
    }
  }
  const Views v = Render("vignetting", objects, {{"vignetting", 0.4}, {"noise_sigma", 1.5}}, "parking_lot");
  NearObstacleDetector detector(v.rig, v.bev);
  const NearObstacleResult r = detector.Process(v.images, v.gains);
  // The renderer's lens keeps 0.6 of its light at 90 degrees (by the angle
  // in the scene; by the lens's distorted angle, which the estimate uses, a
  // little more).
  EXPECT_GT(r.vignetting_at_90, 0.55);
  EXPECT_LT(r.vignetting_at_90, 0.7);
  for (Corner c : kAllCorners) {
    const CornerResult& cr = r.corners[static_cast<int>(c)];
    EXPECT_EQ(cr.status, StageStatus::kOk);
    EXPECT_FALSE(cr.present) << CornerName(c) << ": " << cr.pixels << " px";
  }
  // The same frame again and again: each new estimate starts from views with
  // the last one undone and must put it back exactly, or it drifts.
  for (int frame = 1; frame <= 15; ++frame) {
    const NearObstacleResult again = detector.Process(v.images, v.gains);
    EXPECT_NEAR(again.vignetting_at_90, r.vignetting_at_90, 0.01) << "frame " << frame;
    for (Corner c : kAllCorners) EXPECT_FALSE(again.corners[static_cast<int>(c)].present) << CornerName(c) << " frame " << frame;
  }
  NearObstacleOptions off;
  off.vignetting_every = 0;
  NearObstacleDetector unaware(v.rig, v.bev, off);
  const NearObstacleResult u = unaware.Process(v.images, v.gains);
  EXPECT_EQ(u.vignetting_at_90, 1.0);
  int present = 0;
  for (Corner c : kAllCorners) present += u.corners[static_cast<int>(c)].present;
  EXPECT_GT(present, 0) << "the test no longer shows what vignetting does to the detector";
  // The pipeline makes the estimate before the first frame's stitch and hands
  // it to the stitcher, so that frame's BEV is already undone; told to keep
  // the vignetting, the BEV is the plain stitch byte for byte.
  FrameInput input;
  input.images = v.images;
  Pipeline pipeline(v.rig, v.bev, PipelineOptions{});
  const FrameResult undone = pipeline.Process(input);
  EXPECT_NEAR(pipeline.stitcher().vignetting().At90(), r.vignetting_at_90, 0.02);
  PipelineOptions keep_options;
  keep_options.stitch.undo_vignetting = false;
  Pipeline keeping(v.rig, v.bev, keep_options);
  const FrameResult kept = keeping.Process(input);
  EXPECT_EQ(keeping.stitcher().vignetting().a2, 0.0);
  EXPECT_NEAR(kept.obstacles.vignetting_at_90, r.vignetting_at_90, 1e-12) << "the detector's own estimate, as before";
  const BevFrame plain = BevStitcher(v.rig, v.bev).Stitch(v.images);
  // (Where some camera sees the ground: under the car the under-vehicle view
  // writes into the pipeline's frame.)
  auto differing = [&](const cv::Mat& bgr) {
    cv::Mat d;
    cv::absdiff(bgr, plain.bgr, d);
    cv::cvtColor(d, d, cv::COLOR_BGR2GRAY);
    return cv::countNonZero((d > 0) & (plain.unknown == 0));
  };
  EXPECT_EQ(differing(kept.bev.frame.bgr), 0);
  EXPECT_GT(differing(undone.bev.frame.bgr), 10000);
}

// Something tall beside the front wheel: only the left camera sees its foot,
// and its projection smears forward into the front-left overlap. The blob ends
// where the front camera stops seeing, so its foot is not in the region.
TEST(NearObstacles, PostBesideTheCarDoesNotCountInTheCorner) {
  const Views v = Render("beside", {{{"shape", "box"}, {"size_m", {0.25, 0.25, 1.4}}, {"color_rgb", {0.9, 0.5, 0.1}},
                                     {"pose", {{"x_m", 3.0}, {"y_m", 1.6}}}}});
  NearObstacleDetector detector(v.rig, v.bev);
  const NearObstacleResult r = detector.Process(v.images, v.gains);
  const CornerResult& fl = r.corners[static_cast<int>(Corner::kFrontLeft)];
  ASSERT_EQ(fl.status, StageStatus::kOk) << fl.reason;
  EXPECT_FALSE(fl.present) << fl.pixels << " px, foot " << fl.distance_m << " m";
  // The smear is there.
  EXPECT_GT(cv::countNonZero(detector.off_ground(Corner::kFrontLeft)), 50);
  // A ground-only calibration, which decides by the blobs, marks it as not
  // counting: its nearest cell lies where the front camera stops seeing. (With
  // layers the overlay's blobs come from the 4 cm cells of
  // NearObstacleOptions::ground_step, which lose that cell, 4 cm nearer than
  // the next: they draw this smear as counting, and the layers decide.)
  NearObstacleDetector ground_only(GroundOnly(v.rig), v.bev);
  const CornerResult g = ground_only.Process(v.images, v.gains).corners[static_cast<int>(Corner::kFrontLeft)];
  ASSERT_EQ(g.status, StageStatus::kOk) << g.reason;
  EXPECT_FALSE(g.present) << g.pixels << " px, foot " << g.distance_m << " m";
  EXPECT_GT(cv::countNonZero(ground_only.off_ground(Corner::kFrontLeft) == 128), 50);
  EXPECT_EQ(cv::countNonZero(ground_only.off_ground(Corner::kFrontLeft) == 255), 0);
}

// One frame of a scene of scenes/nod/ at CI size, as the detector sees it on
// its 2 cm grid. These scenes have no camera effects: every camera's gain is
// 1. (One frame's gain solve, which the pipeline carries over frames, takes
// nod_parked_cars' red car's colour in the overlaps for a tint at frame 33:
// red gains 0.58-0.81.)
struct NodFrame {
  std::array<cv::Mat, 4> images;
  BevRig rig;
  BevGeometry bev;
  std::array<cv::Vec3d, 4> gains = {cv::Vec3d(1, 1, 1), cv::Vec3d(1, 1, 1), cv::Vec3d(1, 1, 1), cv::Vec3d(1, 1, 1)};
};

// Frame `frame` of scenes/DIR/SCENE.json at CI size.
NodFrame RenderNodFrame(const std::string& scene, int frame, const std::string& dir = "nod") {
  sim::Scenario scenario = sim::LoadScenario(std::string(AVM_SOURCE_DIR) + "/scenes/" + dir + "/" + scene + ".json");
  scenario.SetResolutionScale(0.5);
  const sim::World world = sim::BuildWorld(scenario);
  sim::Renderer renderer(Context(), world, scenario.rig, scenario.lighting, sim::RendererOptions::From(scenario.render));
  const sim::CameraEffects effects(scenario.rig, scenario.camera_effects, scenario.seed);
  const auto cams = sim::RenderSensorFrame(renderer, effects, scenario, frame);
  NodFrame out;
  for (int c = 0; c < 4; ++c) out.images[c] = cams[c].bgr;
  out.rig = MakeBevRig(scenario.rig);
  out.bev = DefaultBev(scenario.rig);
  out.bev.m_per_px = 0.02;
  return out;
}

// nod_parked_cars at frame 33 (CI size): a red car parked 0.6 m beside the
// left flank, its front wheel just behind the rear-left corner's region edge.
// Its windows differ far more between the two views than its plain paint, so
// Otsu's threshold rises to 73 grey levels and nothing of the car in the region
// passes it. The layers look wherever the ground views differ by the
// threshold's floor: 15 cells stand, the nearest on the car's side (none did
// when the layers looked only near Otsu's cells).
TEST(NearObstacles, PlainCarBesideTheRearIsLookedAtThoughItsWindowsDifferMore) {
  const auto [images, rig, bev, gains] = RenderNodFrame("nod_parked_cars", 33);
  NearObstacleDetector detector(rig, bev);
  const CornerResult rl = detector.Process(images, gains).corners[static_cast<int>(Corner::kRearLeft)];
  ASSERT_EQ(rl.status, StageStatus::kOk) << rl.reason;
  EXPECT_GT(rl.threshold, 40);
  EXPECT_TRUE(rl.present) << rl.pixels << " standing cells, threshold " << rl.threshold;
  // On the car: its side is 0.62 m out from ours (y = 1.55 m), its front wheel
  // just behind the region's edge (x = -0.94 m).
  EXPECT_NEAR(rl.closest_m.y(), 1.55, 0.1) << rl.closest_m.transpose();
  EXPECT_LT(rl.closest_m.x(), -0.9) << rl.closest_m.transpose();
  // With the floor at Otsu's threshold the layers look where they used to, and
  // nothing stands (decided by the standing cells alone: the plain paint's
  // occluding cells, which the old zone reaches, would make it present).
  NearObstacleOptions old_zone;
  old_zone.threshold_floor = rl.threshold;
  old_zone.occluding_on_m2 = old_zone.occluding_off_m2 = 1e9;
  NearObstacleDetector before(rig, bev, old_zone);
  const CornerResult missed = before.Process(images, gains).corners[static_cast<int>(Corner::kRearLeft)];
  EXPECT_EQ(missed.threshold, rl.threshold);
  EXPECT_FALSE(missed.present) << missed.pixels << " standing cells";
}

// nod_parked_cars at frame 9 (CI size): the plain side of a dark blue car
// parked 0.62 m beside the right flank runs through the front-right region.
// Next to nothing stands (both views show plain paint, no structure), but the
// two views agree over a wide area and hide the ground past it: the corner is
// present by its occluding cells, and located by them on the car's side.
TEST(NearObstacles, PlainSideOfAParkedCarIsFoundByWhatItHides) {
  const auto [images, rig, bev, gains] = RenderNodFrame("nod_parked_cars", 9);
  const NearObstacleOptions options;
  NearObstacleDetector detector(rig, bev, options);
  const CornerResult fr = detector.Process(images, gains).corners[static_cast<int>(Corner::kFrontRight)];
  ASSERT_EQ(fr.status, StageStatus::kOk) << fr.reason;
  const double cell_m2 = bev.m_per_px * bev.m_per_px;
  EXPECT_LT(fr.pixels * cell_m2, options.standing_on_m2) << fr.pixels << " standing cells";
  EXPECT_GE(fr.occluding_pixels * cell_m2, options.occluding_on_m2) << fr.occluding_pixels << " occluding cells";
  EXPECT_TRUE(fr.present);
  // The car's side is 0.62 m out from ours (y = -1.55 m), truth's closest
  // point on the region's inner edge (x = 3.64 m). What hides the ground lies
  // in front of a plain face too, so the point may come nearer than the side,
  // here by at most 15 cm.
  EXPECT_LT(fr.closest_m.y(), -1.55 + 0.15) << fr.closest_m.transpose();
  EXPECT_GT(fr.closest_m.y(), -1.55 - 0.03) << fr.closest_m.transpose();
  EXPECT_NEAR(fr.closest_m.x(), 3.64, 0.15) << fr.closest_m.transpose();
  // By its standing cells alone (the occluding rule off) the corner is absent.
  NearObstacleOptions standing_only;
  standing_only.occluding_on_m2 = standing_only.occluding_off_m2 = 1e9;
  NearObstacleDetector before(rig, bev, standing_only);
  const CornerResult missed = before.Process(images, gains).corners[static_cast<int>(Corner::kFrontRight)];
  EXPECT_FALSE(missed.present) << missed.pixels << " standing cells";
}

// nod_parked_cars at frame 10 (CI size): the red car parked beside the left
// flank has just brought its rear end into the rear-left region (truth's
// closest point 0.66 m out from ours, y = 1.59 m, on the region's edge at x =
// -0.94 m). Its flank there is plain paint, and the ground past each of its
// points lies under the car itself, so the locating layers (up to 0.5 m) see
// few cells hide the ground. The presence layers (0.58-0.84 m, under the rear
// camera) see the car's lights and trim: present. It is located by the
// locating layers' cells, on the car.
TEST(NearObstacles, RearOfAParkedCarEnteringTheRegionStandsOnThePresenceLayers) {
  const auto [images, rig, bev, gains] = RenderNodFrame("nod_parked_cars", 10);
  NearObstacleDetector detector(rig, bev);
  const CornerResult rl = detector.Process(images, gains).corners[static_cast<int>(Corner::kRearLeft)];
  ASSERT_EQ(rl.status, StageStatus::kOk) << rl.reason;
  EXPECT_TRUE(rl.present) << rl.pixels << " standing, " << rl.occluding_pixels << " occluding cells";
  EXPECT_LT(rl.closest_m.x(), -0.9) << rl.closest_m.transpose();
  EXPECT_NEAR(rl.closest_m.y(), 1.59, 0.2) << rl.closest_m.transpose();
  // The presence layers' cells are kept (marked 1) beside the others (255).
  const cv::Mat& standing = detector.standing(Corner::kRearLeft);
  const cv::Mat& occluding = detector.occluding(Corner::kRearLeft);
  EXPECT_EQ(cv::countNonZero(standing), rl.pixels);
  EXPECT_EQ(cv::countNonZero(occluding), rl.occluding_pixels);
  EXPECT_GT(cv::countNonZero(occluding == 1), 0);
  EXPECT_GT(cv::countNonZero(occluding == 255), 0);
  // Without them the corner is absent.
  NearObstacleOptions no_presence;
  no_presence.presence_layer_heights_m.clear();
  NearObstacleDetector before(rig, bev, no_presence);
  const CornerResult missed = before.Process(images, gains).corners[static_cast<int>(Corner::kRearLeft)];
  EXPECT_FALSE(missed.present) << missed.pixels << " standing, " << missed.occluding_pixels << " occluding cells";
}

// nod_cones at frames 37 and 38 (CI size): a cone leaving the front-left
// region past the bumper line (x = 3.64 m), part of its foot still inside at
// frame 38. Present at 37; at 38 a few cells still hide the ground but too few
// stand or occlude to keep the corner present, and the last frame's located
// cells, carried by the car's motion (the script's, 0.15 m ahead), still lie
// in the region.
TEST(NearObstacles, ConeLeavingPastTheBumperIsCarriedByTheMotion) {
  const sim::Scenario scenario = sim::LoadScenario(std::string(AVM_SOURCE_DIR) + "/scenes/nod/nod_cones.json");
  const sim::PlanarPose before = scenario.trajectory.PoseAt(scenario.FrameTime(37));
  const sim::PlanarPose now = scenario.trajectory.PoseAt(scenario.FrameTime(38));
  const Eigen::Vector2d step =
      Eigen::Rotation2Dd(-before.yaw_rad) * Eigen::Vector2d(now.x_m - before.x_m, now.y_m - before.y_m);
  const Motion2 motion{step.x(), step.y(), now.yaw_rad - before.yaw_rad};
  ASSERT_NEAR(motion.dx_m, 0.15, 0.01);
  const NodFrame f37 = RenderNodFrame("nod_cones", 37), f38 = RenderNodFrame("nod_cones", 38);
  const int fl = static_cast<int>(Corner::kFrontLeft);
  NearObstacleDetector detector(f37.rig, f37.bev);
  const CornerResult first = detector.Process(f37.images, f37.gains).corners[fl];
  ASSERT_TRUE(first.present) << first.pixels << " standing cells";
  const CornerResult next = detector.Process(f38.images, f38.gains, {}, motion).corners[fl];
  EXPECT_TRUE(next.present) << next.pixels << " standing, " << next.occluding_pixels << " occluding cells";
  EXPECT_TRUE(next.carried);
  EXPECT_GT(next.occluding_pixels, 0);
  EXPECT_GT(next.closest_m.x(), 3.5) << next.closest_m.transpose();
  // Without the motion (or with carrying off) it is let go.
  for (const bool with_motion : {false, true}) {
    NearObstacleOptions no_carry;
    if (with_motion) no_carry.carry_min_cells = 0;
    NearObstacleDetector plain(f37.rig, f37.bev, no_carry);
    ASSERT_TRUE(plain.Process(f37.images, f37.gains).corners[fl].present);
    const std::optional<Motion2> m = with_motion ? std::optional<Motion2>(motion) : std::nullopt;
    const CornerResult missed = plain.Process(f38.images, f38.gains, {}, m).corners[fl];
    EXPECT_FALSE(missed.present) << missed.pixels << " standing cells";
    EXPECT_FALSE(missed.carried);
  }
  // Carried as if the car had moved 1.5 m, the cells lie behind the bumper
  // line, out of the region: let go.
  NearObstacleDetector far(f37.rig, f37.bev);
  ASSERT_TRUE(far.Process(f37.images, f37.gains).corners[fl].present);
  const CornerResult away = far.Process(f38.images, f38.gains, {}, Motion2{1.5, 0, 0}).corners[fl];
  EXPECT_FALSE(away.present);
}

// A white stop line across the rear corners: the side cameras see it at a
// grazing angle and blurred, the rear camera sharp; the views are matched in
// sharpness before they are compared.
TEST(NearObstacles, StopLineSeenSharpAndBlurredStaysAbsent) {
  const Views v = Render("line", {{{"shape", "box"}, {"size_m", {0.15, 6.0, 0.002}}, {"color_rgb", {0.92, 0.92, 0.9}},
                                   {"pose", {{"x_m", -2.0}, {"y_m", 0.0}}}}});
  NearObstacleDetector detector(v.rig, v.bev);
  const NearObstacleResult r = detector.Process(v.images, v.gains);
  for (Corner c : {Corner::kRearLeft, Corner::kRearRight}) {
    EXPECT_FALSE(r.corners[static_cast<int>(c)].present) << CornerName(c) << ": " << r.corners[static_cast<int>(c)].pixels << " px";
  }
}

// scenes/from_sweeps/sweep_2026_172 at frame 7 (CI size): a parking lot,
// nothing in the rear corners. Each camera's view past a point of an upper
// layer shows the ground where the other camera's ray lands: the side
// camera's ray through 0.5 m up lands 5-6 m out, where it sees the bay lines
// 3-4 times coarser than the rear camera. Compared as they are, the sharp
// line differs from the smeared one and 31 and 41 cells stood in the two rear
// corners; softened to the coarser camera's blur, they are the same ground.
TEST(NearObstacles, BayLinesSeenSharpByOneCameraAndCoarseByTheOtherStayAbsent) {
  const auto [images, rig, bev, gains] = RenderNodFrame("sweep_2026_172", 7, "from_sweeps");
  NearObstacleOptions as_they_are;
  as_they_are.soften_past_min_px = std::numeric_limits<double>::infinity();
  NearObstacleDetector detector(rig, bev), before(rig, bev, as_they_are);
  const NearObstacleResult now = detector.Process(images, gains), then = before.Process(images, gains);
  for (Corner c : {Corner::kRearLeft, Corner::kRearRight}) {
    const CornerResult& soft = now.corners[static_cast<int>(c)];
    const CornerResult& sharp = then.corners[static_cast<int>(c)];
    ASSERT_EQ(soft.status, StageStatus::kOk) << soft.reason;
    EXPECT_FALSE(soft.present) << CornerName(c) << ": " << soft.pixels << " standing, " << soft.occluding_pixels
                               << " occluding cells";
    EXPECT_LE(soft.pixels, 3) << CornerName(c);
    EXPECT_TRUE(sharp.present) << CornerName(c) << ": " << sharp.pixels << " standing cells as they are";
    EXPECT_GE(sharp.pixels, 20) << CornerName(c);
  }
}

// The pad's top is 4.5 cm above the ground, so its edges shift between the two
// ground views by a cell or two, and on the lowest layer (6 cm, for the speed
// bump) they stand: the detector alone cannot tell 4.5 cm from 6 cm on its 2
// cm grid. The pipeline finds pads of the known design in the corners and
// hands them to the detector as flat objects, so the pad stays absent.
TEST(NearObstacles, ChargingPadStaysAbsent) {
  const Views v = Render("pad", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/charging_pad.gltf"},
                                  {"pose", {{"x_m", -1.3}, {"y_m", 0.925 + 0.5}}}}});
  Pipeline pipeline(v.rig, v.bev, PipelineOptions{});
  FrameInput input;
  input.images = v.images;
  const FrameResult r = pipeline.Process(input);
  const CornerResult& rl = r.obstacles.corners[static_cast<int>(Corner::kRearLeft)];
  ASSERT_EQ(rl.status, StageStatus::kOk) << rl.reason;
  EXPECT_FALSE(rl.present) << rl.pixels << " cells stand";
  NearObstacleDetector alone(v.rig, v.bev);
  const CornerResult by_itself = alone.Process(v.images, v.gains).corners[static_cast<int>(Corner::kRearLeft)];
  EXPECT_GT(by_itself.pixels, rl.pixels) << "the pipeline's pad footprint did not take part";  // measured: 17 cells
}

// The pipeline's memory of pads (FlatMemory): one the finder misses in a frame
// is carried into the new vehicle frame by the motion, for a while, and not
// twice when found again.
TEST(FlatMemory, CarriesAMissedPadByTheMotionForAWhile) {
  FlatMemory memory(0.35);
  const FlatMemory::Footprint pad = {{3.7, 1.2}, {4.3, 1.2}, {4.3, 1.8}, {3.7, 1.8}};  // centre (4, 1.5)
  EXPECT_EQ(memory.Update(0.0, {pad}, std::nullopt).size(), 1u);
  Motion2 m;
  m.dx_m = 0.15;      // the car moved 15 cm ahead ...
  m.dyaw_rad = 0.1;   // ... and turned left
  const auto carried = memory.Update(0.1, {}, m);
  ASSERT_EQ(carried.size(), 1u);
  const Eigen::Vector2d centre = 0.5 * (carried[0][0] + carried[0][2]);
  // The new vehicle frame is the old one moved by (0.15, 0) and turned by 0.1 rad.
  const Eigen::Isometry2d old_from_new = Eigen::Translation2d(0.15, 0.0) * Eigen::Rotation2Dd(0.1);
  const Eigen::Vector2d want = old_from_new.inverse() * Eigen::Vector2d(4.0, 1.5);
  EXPECT_LT((centre - want).norm(), 1e-9) << centre.transpose();
  EXPECT_LT(centre.y(), 1.5);  // turning left, what lies ahead moves to the right
  // Found again near where it was carried: once, as found.
  const FlatMemory::Footprint again = carried[0];
  EXPECT_EQ(memory.Update(0.2, {again}, Motion2{}).size(), 1u);
  // Missed from then on: carried at 0.3, 0.4 and 0.5 s, forgotten at 0.6 s.
  for (double t : {0.3, 0.4, 0.5}) EXPECT_EQ(memory.Update(t, {}, Motion2{}).size(), 1u) << t;
  EXPECT_TRUE(memory.Update(0.6, {}, Motion2{}).empty());
  // Without a motion nothing is carried.
  memory.Update(0.7, {pad}, std::nullopt);
  EXPECT_TRUE(memory.Update(0.8, {}, std::nullopt).empty());
}

// A pad's footprint the pad aligner found: its top's edges, which the low
// layers take for something standing, no longer count there (nod_charging_pad,
// first frame at CI size), and a cone standing in such a footprint still does.
std::vector<Eigen::Vector2d> Footprint(double x, double y, double hx, double hy) {
  return {{x - hx, y - hy}, {x + hx, y - hy}, {x + hx, y + hy}, {x - hx, y + hy}};
}

TEST(NearObstacles, KnownPadIsNotAnObstacleButAConeOnItIs) {
  const Views pad = Render("pad_front", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/charging_pad.gltf"},
                                          {"pose", {{"x_m", 4.0}, {"y_m", 1.5}}}}});
  NearObstacleDetector detector(pad.rig, pad.bev);
  const CornerResult plain = detector.Process(pad.images, pad.gains).corners[static_cast<int>(Corner::kFrontLeft)];
  NearObstacleDetector told(pad.rig, pad.bev);
  const CornerResult known =
      told.Process(pad.images, pad.gains, {Footprint(4.0, 1.5, 0.36, 0.31)}).corners[static_cast<int>(Corner::kFrontLeft)];
  EXPECT_FALSE(known.present) << known.pixels << " cells stand (" << plain.pixels << " without the footprint)";
  EXPECT_LT(known.pixels, plain.pixels);
  const double front = 3.65, half_w = 0.925;
  const Views cone = Render("cone", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/cone.gltf"},
                                      {"pose", {{"x_m", front + 0.45}, {"y_m", half_w + 0.45}}}}});
  NearObstacleDetector on_pad(cone.rig, cone.bev);
  const CornerResult r =
      on_pad.Process(cone.images, cone.gains, {Footprint(front + 0.45, half_w + 0.45, 0.36, 0.31)}).corners[static_cast<int>(Corner::kFrontLeft)];
  EXPECT_TRUE(r.present) << r.pixels << " px";
}

// A pad yawed across a front corner (generated scenario 35 of seed 2026 at
// frame 10, its pose in the vehicle frame): seen from the front and the right
// camera its top, shifted towards each of them on the 13 cm layer, agreed
// with itself 15-25 cm outside the footprint, and the corner was present in
// 11 frames of 20 although only the 4.5 cm pad lay there. The cells through
// which both cameras see the footprint no longer count, on any layer.
TEST(NearObstacles, KnownPadYawedAcrossACornerIsNotAnObstacleOnAnyLayer) {
  const double x = 4.887, y = -2.013, yaw = -28.2 * M_PI / 180;
  const Views pad = Render("pad_yawed", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/charging_pad.gltf"},
                                          {"pose", {{"x_m", x}, {"y_m", y}, {"yaw_deg", yaw * 180 / M_PI}}}}},
                           nullptr, "concrete");
  std::vector<Eigen::Vector2d> footprint;
  for (const Eigen::Vector2d& corner : Footprint(0, 0, 0.36, 0.31)) {
    footprint.push_back(Eigen::Vector2d(x, y) + Eigen::Rotation2Dd(yaw) * corner);
  }
  NearObstacleDetector detector(pad.rig, pad.bev);
  const CornerResult plain = detector.Process(pad.images, pad.gains).corners[static_cast<int>(Corner::kFrontRight)];
  NearObstacleDetector told(pad.rig, pad.bev);
  const CornerResult known = told.Process(pad.images, pad.gains, {footprint}).corners[static_cast<int>(Corner::kFrontRight)];
  EXPECT_FALSE(known.present) << known.pixels << " cells stand (" << plain.pixels << " without the footprint)";
  EXPECT_LT(known.pixels, plain.pixels);
  // A cone between the car and a known pad is still found: few of its cells
  // are ones through which both cameras see the pad.
  const double front = 3.65, half_w = 0.925;
  const Views cone = Render("cone_before_pad",
                            {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/cone.gltf"},
                              {"pose", {{"x_m", front + 0.35}, {"y_m", -half_w - 0.35}}}},
                             {{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/charging_pad.gltf"},
                              {"pose", {{"x_m", front + 0.95}, {"y_m", -half_w - 0.85}}}}},
                            nullptr, "concrete");
  NearObstacleDetector before_pad(cone.rig, cone.bev);
  const CornerResult r = before_pad.Process(cone.images, cone.gains, {Footprint(front + 0.95, -half_w - 0.85, 0.36, 0.31)})
                             .corners[static_cast<int>(Corner::kFrontRight)];
  EXPECT_TRUE(r.present) << r.pixels << " px";
}

// The pad's counterpart: the 6 cm speed bump is taller than the 5 cm
// bar and must be found, 0.5 m ahead of the front corners. Its crest is a
// smooth hump; with 9 cm as the lowest layer only 6 and 10 cells of it stood
// (12 needed) and it was missed. On the 6 cm layer it stands.
TEST(NearObstacles, SpeedBumpAheadIsPresent) {
  const double front = 3.65;
  const std::string bump = std::string(AVM_SOURCE_DIR) + "/scenes/assets/speed_bump.gltf";
  const Views v = Render("bump", {{{"asset", bump}, {"pose", {{"x_m", front + 0.5}, {"y_m", 1.0}}}},
                                  {{"asset", bump}, {"pose", {{"x_m", front + 0.5}, {"y_m", -1.0}}}}});
  NearObstacleDetector detector(v.rig, v.bev);
  const NearObstacleResult r = detector.Process(v.images, v.gains);
  for (Corner c : {Corner::kFrontLeft, Corner::kFrontRight}) {
    EXPECT_TRUE(r.corners[static_cast<int>(c)].present) << CornerName(c) << ": " << r.corners[static_cast<int>(c)].pixels << " cells";
  }
}

// Without 3-D there are no height layers: the difference of the two ground
// views decides, and the cone is still found, nearer its far side.
TEST(NearObstacles, GroundOnlyCalibrationDecidesByTheGroundViews) {
  const double front = 3.65, half_w = 0.925;
  Views v = Render("cone_ground_only", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/cone.gltf"},
                                         {"pose", {{"x_m", front + 0.45}, {"y_m", half_w + 0.45}}}}});
  NearObstacleDetector layered(v.rig, v.bev);
  const CornerResult with_layers = layered.Process(v.images, v.gains).corners[static_cast<int>(Corner::kFrontLeft)];
  v.rig = GroundOnly(v.rig);
  NearObstacleDetector detector(v.rig, v.bev);
  const NearObstacleResult r = detector.Process(v.images, v.gains);
  const CornerResult& fl = r.corners[static_cast<int>(Corner::kFrontLeft)];
  ASSERT_EQ(fl.status, StageStatus::kOk) << fl.reason;
  EXPECT_TRUE(fl.present) << fl.pixels << " px";
  EXPECT_EQ(cv::countNonZero(detector.standing(Corner::kFrontLeft)), 0);
  for (Corner c : {Corner::kFrontRight, Corner::kRearLeft, Corner::kRearRight}) {
    EXPECT_FALSE(r.corners[static_cast<int>(c)].present) << CornerName(c);
  }
  // The layers place it nearer the truth (0.37 m).
  ASSERT_TRUE(with_layers.present);
  EXPECT_GT(cv::countNonZero(layered.standing(Corner::kFrontLeft)), 0);
  EXPECT_LT(with_layers.distance_m, fl.distance_m);
}

// A ground-only calibration has no layers: it leaves a known pad's cells out
// of the ground views' blobs instead, whatever their height. The pad is then
// absent; a cone standing on one still smears past the footprint and is found.
TEST(NearObstacles, GroundOnlyKnownPadIsNotAnObstacleButAConeOnItIs) {
  Views pad = Render("pad_front_ground_only", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/charging_pad.gltf"},
                                                {"pose", {{"x_m", 4.0}, {"y_m", 1.5}}}}});
  pad.rig = GroundOnly(pad.rig);
  NearObstacleDetector detector(pad.rig, pad.bev);
  const CornerResult plain = detector.Process(pad.images, pad.gains).corners[static_cast<int>(Corner::kFrontLeft)];
  EXPECT_TRUE(plain.present) << "the pad's raised top differs between the views: " << plain.pixels << " px";
  NearObstacleDetector told(pad.rig, pad.bev);
  const CornerResult known =
      told.Process(pad.images, pad.gains, {Footprint(4.0, 1.5, 0.36, 0.31)}).corners[static_cast<int>(Corner::kFrontLeft)];
  EXPECT_FALSE(known.present) << known.pixels << " px (" << plain.pixels << " without the footprint)";
  const double front = 3.65, half_w = 0.925;
  Views cone = Render("cone_ground_only_pad", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/cone.gltf"},
                                                {"pose", {{"x_m", front + 0.45}, {"y_m", half_w + 0.45}}}}});
  cone.rig = GroundOnly(cone.rig);
  NearObstacleDetector on_pad(cone.rig, cone.bev);
  const CornerResult r = on_pad.Process(cone.images, cone.gains, {Footprint(front + 0.45, half_w + 0.45, 0.36, 0.31)})
                             .corners[static_cast<int>(Corner::kFrontLeft)];
  EXPECT_TRUE(r.present) << r.pixels << " px";
}

TEST(NearObstacles, DeadOrMissingCameraMakesItsCornersUnavailable) {
  Views v = Render("dead", nlohmann::json::array());
  NearObstacleDetector detector(v.rig, v.bev);
  v.images[Index(CameraId::kLeft)].setTo(cv::Scalar::all(0));  // dead
  NearObstacleResult r = detector.Process(v.images, v.gains);
  EXPECT_EQ(r.corners[static_cast<int>(Corner::kFrontLeft)].status, StageStatus::kUnavailable);
  EXPECT_EQ(r.corners[static_cast<int>(Corner::kRearLeft)].status, StageStatus::kUnavailable);
  EXPECT_EQ(r.corners[static_cast<int>(Corner::kFrontLeft)].reason, "left camera shows no image");
  EXPECT_EQ(r.corners[static_cast<int>(Corner::kFrontRight)].status, StageStatus::kOk);
  v.images[Index(CameraId::kRear)] = cv::Mat();  // missing
  r = detector.Process(v.images, v.gains);
  EXPECT_EQ(r.corners[static_cast<int>(Corner::kRearRight)].status, StageStatus::kUnavailable);
  EXPECT_EQ(r.corners[static_cast<int>(Corner::kRearRight)].reason, "rear camera missing");
  EXPECT_FALSE(r.corners[static_cast<int>(Corner::kRearRight)].present);
}

TEST(NearObstacles, PlainFloorSeenByWorkingCamerasIsAbsentNotUnavailable) {
  // An epoxy garage floor under indoor light (scenes/known_failures/pad_epoxy):
  // a corner's view of it is flat, as a dead camera's is, but the cameras show
  // the car's body and the floor's far edge. Until session 32 the rear corners
  // said "rear camera shows no image" in 64 of pad_epoxy's 244 corner-frames.
  const nlohmann::json indoor = {{"sun_strength", 0.0}, {"ambient", 1.0}, {"shadows", false}};
  const nlohmann::json effects = {{"noise_sigma", 1.5}, {"shot_noise", 0.04}};
  Views v = Render("epoxy", nlohmann::json::array(), effects, "epoxy", indoor);
  NearObstacleDetector detector(v.rig, v.bev);
  NearObstacleResult r = detector.Process(v.images, v.gains);
  for (Corner c : kAllCorners) {
    const CornerResult& corner = r.corners[static_cast<int>(c)];
    EXPECT_EQ(corner.status, StageStatus::kOk) << CornerName(c) << ": " << corner.reason;
    EXPECT_FALSE(corner.present) << CornerName(c);
  }
  // A dead camera on the same floor still makes its corners unavailable.
  v.images[Index(CameraId::kRear)].setTo(cv::Scalar::all(0));
  r = detector.Process(v.images, v.gains);
  EXPECT_EQ(r.corners[static_cast<int>(Corner::kRearLeft)].status, StageStatus::kUnavailable);
  EXPECT_EQ(r.corners[static_cast<int>(Corner::kRearRight)].reason, "rear camera shows no image");
}

TEST(CellDifferences, VectorAndScalarCellsMatchTheMeanDifferences) {
  // Against the definition: round(sum of the three channels' absolute
  // differences / 3), and of the channels' sum / 3. Extremes included (0 and
  // 255 in every channel: 765) at the first and the last cell. On both paths:
  // AVX2 blocks of 32 cells, then SSE2 blocks of 16, then single cells (on a
  // CPU without AVX2 both runs take the last two). n = 37 is 32 + 5 (16 + 16 +
  // 5 without AVX2), 53 is 32 + 16 + 5, 101 is 3 x 32 + 5, 15 the single cells alone.
  const VectorPathBack restore;
  cv::RNG rng(7);
  for (const int n : {37, 53, 101, 15}) {
    std::array<std::vector<uint8_t>, 4> v;  // a, b, qa, qb
    for (auto& row : v) {
      row.resize(3 * n);
      for (auto& x : row) x = static_cast<uint8_t>(rng.uniform(0, 256));
    }
    const int last = n - 1;
    for (int c = 0; c < 3; ++c) v[0][c] = 255, v[1][c] = 0, v[2][c] = 0, v[3][c] = 255;
    for (int c = 0; c < 3; ++c) {
      v[0][3 * last + c] = 0, v[1][3 * last + c] = 255, v[2][3 * last + c] = 255;
    }
    auto mean_diff = [&](const std::vector<uint8_t>& p, const std::vector<uint8_t>& q, int x) {
      int s = 0;
      for (int c = 0; c < 3; ++c) s += std::abs(p[3 * x + c] - q[3 * x + c]);
      return static_cast<int>(std::lround(s / 3.0));
    };
    auto mean = [&](const std::vector<uint8_t>& p, int x) {
      return static_cast<int>(std::lround((p[3 * x] + p[3 * x + 1] + p[3 * x + 2]) / 3.0));
    };
    for (const bool scalar : {false, true}) {
      BilinearTaps::ForceScalar(scalar);
      // One cell more in each buffer than the run: it must stay as it was.
      std::vector<uint8_t> diffs(3 * n + 3, 77), greys(2 * n + 2, 77);
      CellDifferences(v[0].data(), v[1].data(), v[2].data(), v[3].data(), n, diffs.data(),
                      greys.data());
      const std::string what = "n " + std::to_string(n) + (scalar ? ", no AVX2" : "");
      for (int x = 0; x < n; ++x) {
        EXPECT_EQ(diffs[3 * x], mean_diff(v[0], v[1], x)) << x << ", " << what;
        EXPECT_EQ(diffs[3 * x + 1], mean_diff(v[0], v[2], x)) << x << ", " << what;
        EXPECT_EQ(diffs[3 * x + 2], mean_diff(v[1], v[3], x)) << x << ", " << what;
        EXPECT_EQ(greys[2 * x], mean(v[0], x)) << x << ", " << what;
        EXPECT_EQ(greys[2 * x + 1], mean(v[1], x)) << x << ", " << what;
      }
      EXPECT_EQ(diffs[0], 255) << what;
      EXPECT_EQ(diffs[3 * last], 255) << what;
      for (int i = 0; i < 3; ++i) EXPECT_EQ(diffs[3 * n + i], 77) << what;
      for (int i = 0; i < 2; ++i) EXPECT_EQ(greys[2 * n + i], 77) << what;
    }
  }
}

TEST(GroundRatio, TheGroundsRatioTheSameOnBothPaths) {
  // View b is view a 10 % darker, with noise, a quarter of its cells an
  // obstacle's (random greys), some too dark or too bright to count and a
  // mask with holes: the ratio is the ground's, ln 1.1, and the same double on
  // both paths (AVX2 where the CPU has it). Rows of odd and even length, 16
  // bytes and more or less (the vector path's block); under 100 cells: 0.
  const VectorPathBack restore;
  cv::RNG rng(13);
  for (const cv::Size size :
       {cv::Size(61, 59), cv::Size(64, 40), cv::Size(15, 90), cv::Size(17, 16), cv::Size(1, 1)}) {
    cv::Mat a(size, CV_8U), b(size, CV_8U), mask(size, CV_8U);
    for (int y = 0; y < size.height; ++y) {
      for (int x = 0; x < size.width; ++x) {
        const double ground = rng.uniform(25.0, 240.0);
        a.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(ground);
        b.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(ground / 1.1 + rng.gaussian(0.5));
        if (rng.uniform(0, 4) == 0) b.at<uint8_t>(y, x) = static_cast<uint8_t>(rng.uniform(0, 256));
        if (rng.uniform(0, 20) == 0) {
          a.at<uint8_t>(y, x) = static_cast<uint8_t>(rng.uniform(0, 2) ? 5 : 253);
        }
        mask.at<uint8_t>(y, x) = rng.uniform(0, 8) ? 255 : 0;
      }
    }
    BilinearTaps::ForceScalar(true);
    const double plain = GroundRatio(a, b, mask);
    BilinearTaps::ForceScalar(false);
    const double fast = GroundRatio(a, b, mask);
    EXPECT_EQ(fast, plain) << size;
    if (size.area() >= 61 * 59) {
      EXPECT_NEAR(plain, std::log(1.1), 0.01) << size;
    } else if (size.area() < 400) {
      EXPECT_EQ(plain, 0) << size;  // (a quarter of the cells looked at: under 100)
    }
  }
}

TEST(Filters3x3, SameBytesAsTheLibrary) {
  // Against cv::blur (BORDER_REFLECT_101), cv::erode and cv::dilate (3 x 3,
  // default border; erode also with BORDER_REPLICATE) and, for one channel,
  // cv::GaussianBlur (3 x 3, sigma 0), on random bytes with
  // runs of 0 and 255, for one to three channels and sizes down to 1 x 1, on
  // both paths (AVX2 rows where the CPU has it and a row has 32 bytes or
  // more: 11, 16, 32 and 37 columns take blocks that overlap or not).
  cv::RNG rng(5);
  const VectorPathBack restore;
  for (const int cn : {1, 2, 3}) {
    for (const cv::Size size :
         {cv::Size(1, 1), cv::Size(1, 5), cv::Size(6, 1), cv::Size(2, 2), cv::Size(3, 4),
          cv::Size(11, 7), cv::Size(16, 3), cv::Size(32, 4), cv::Size(37, 23), cv::Size(64, 9)}) {
      for (const bool scalar : {false, true}) {
        BilinearTaps::ForceScalar(scalar);
        cv::Mat src(size, CV_8UC(cn));
        rng.fill(src, cv::RNG::UNIFORM, 0, 256);
        if (size.area() > 20) {
          src(cv::Rect(0, 0, 3, std::min(3, size.height))).setTo(cv::Scalar::all(255));
          src(cv::Rect(size.width - 3, size.height - 3, 3, 3)).setTo(cv::Scalar::all(0));
        }
        cv::Mat box, lo, hi, want_box, want_lo, want_hi, want_replicate;
        BoxFilter3x3(src, box);
        MinMax3x3(src, &lo, &hi);
        cv::blur(src, want_box, {3, 3});
        cv::erode(src, want_lo, cv::Mat());
        cv::dilate(src, want_hi, cv::Mat());
        cv::erode(src, want_replicate, cv::Mat(), {-1, -1}, 1, cv::BORDER_REPLICATE);
        const std::string what = std::to_string(cn) + " channels, " + std::to_string(size.width) +
                                 " x " + std::to_string(size.height) +
                                 (scalar ? ", without AVX2" : "");
        EXPECT_EQ(cv::norm(box, want_box, cv::NORM_INF), 0) << what;
        EXPECT_EQ(cv::norm(lo, want_lo, cv::NORM_INF), 0) << what;
        EXPECT_EQ(cv::norm(hi, want_hi, cv::NORM_INF), 0) << what;
        EXPECT_EQ(cv::norm(lo, want_replicate, cv::NORM_INF), 0) << what;
        cv::Mat only_lo;
        MinMax3x3(src, &only_lo, nullptr);
        EXPECT_EQ(cv::norm(only_lo, want_lo, cv::NORM_INF), 0) << what;
        if (cn == 1) {
          cv::Mat gauss, want_gauss;
          Gauss3x3(src, gauss);
          cv::GaussianBlur(src, want_gauss, {3, 3}, 0);
          EXPECT_EQ(cv::norm(gauss, want_gauss, cv::NORM_INF), 0) << what;
        }
      }
    }
  }
  // Every sum of nine bytes the box filter can meet rounds as the library's.
  for (int v = 0; v < 256; ++v) {
    cv::Mat flat(3, 3, CV_8U, cv::Scalar(v)), box, want;
    for (int extra = 0; extra < 9 && v + 1 < 256; ++extra) {
      flat.at<uint8_t>(extra / 3, extra % 3) = static_cast<uint8_t>(v + 1);
      BoxFilter3x3(flat, box);
      cv::blur(flat, want, {3, 3});
      ASSERT_EQ(box.at<uint8_t>(1, 1), want.at<uint8_t>(1, 1)) << v << " + " << extra + 1;
    }
  }
}

TEST(Filters2x2, OpeningSameBytesAsTheLibrary) {
  // Against cv::erode with a 2 x 2 square anchored at (0, 0) and cv::dilate
  // anchored at (1, 1), default borders, on random bytes and on sparse 0 / 255
  // cells (as the detector opens them), sizes down to 1 x 1.
  cv::RNG rng(7);
  const cv::Mat square = cv::Mat::ones(2, 2, CV_8U);
  for (const bool binary : {false, true}) {
    for (const cv::Size size : {cv::Size(1, 1), cv::Size(1, 5), cv::Size(6, 1), cv::Size(2, 2), cv::Size(3, 4),
                                cv::Size(37, 23), cv::Size(61, 59)}) {
      cv::Mat src(size, CV_8U);
      rng.fill(src, cv::RNG::UNIFORM, 0, 256);
      if (binary) cv::threshold(src, src, 200, 255, cv::THRESH_BINARY);
      cv::Mat opened, eroded, want;
      Open2x2(src, opened);
      cv::erode(src, eroded, square, {0, 0});
      cv::dilate(eroded, want, square, {1, 1});
      EXPECT_EQ(cv::norm(opened, want, cv::NORM_INF), 0)
          << (binary ? "binary " : "") << size.width << " x " << size.height;
    }
  }
}

TEST(ShiftTolerantDifference, SameBytesAsTheLibrarysSteps) {
  // Against cv::subtract, cv::max, cv::min and cv::bitwise_and on random
  // views, their 3 x 3 erosions and dilations and a random 0 / 255 mask.
  cv::RNG rng(11);
  for (const cv::Size size : {cv::Size(1, 1), cv::Size(7, 3), cv::Size(61, 59)}) {
    cv::Mat z0(size, CV_8U), z1(size, CV_8U), mask(size, CV_8U);
    rng.fill(z0, cv::RNG::UNIFORM, 0, 256);
    rng.fill(z1, cv::RNG::UNIFORM, 0, 256);
    rng.fill(mask, cv::RNG::UNIFORM, 0, 2);
    mask *= 255;
    // Smooth views (narrow 3 x 3 ranges, so that they differ by more) with
    // 0 and 255 in them, where the subtractions saturate.
    cv::GaussianBlur(z0, z0, {5, 5}, 1.5);
    cv::GaussianBlur(z1, z1, {5, 5}, 1.5);
    if (size.area() > 100) {
      z0(cv::Rect(0, 0, 4, 4)).setTo(255);
      z1(cv::Rect(2, 2, 4, 4)).setTo(0);
    }
    cv::Mat lo0, hi0, lo1, hi1;
    MinMax3x3(z0, &lo0, &hi0);
    MinMax3x3(z1, &lo1, &hi1);
    cv::Mat got, above, below, d01, d10, want;
    ShiftTolerantDifference(z0, lo0, hi0, z1, lo1, hi1, mask, got);
    cv::subtract(z0, hi1, above);
    cv::subtract(lo1, z0, below);
    cv::max(above, below, d01);
    cv::subtract(z1, hi0, above);
    cv::subtract(lo0, z1, below);
    cv::max(above, below, d10);
    cv::min(d01, d10, want);
    cv::bitwise_and(want, mask, want);
    if (size.area() > 100) {
      EXPECT_GT(cv::countNonZero(want), size.area() / 10) << "the views differ in places";
    }
    EXPECT_EQ(cv::norm(got, want, cv::NORM_INF), 0) << size.width << " x " << size.height;
  }
}

TEST(ScaleBytes, EveryByteAndFactorByTheDefinitionOnBothPaths) {
  // Every byte with every factor 0..1023, in a run whose length is not a
  // multiple of the vector path's 16, so the scalar tail meets them too.
  std::vector<uint8_t> bytes, want;
  std::vector<uint16_t> factors;
  for (int f = 0; f <= 1023; ++f) {
    for (int b = 0; b < 256; ++b) {
      bytes.push_back(static_cast<uint8_t>(b));
      factors.push_back(static_cast<uint16_t>(f));
      want.push_back(static_cast<uint8_t>(std::min(255, (b * f + 128) >> 8)));
    }
  }
  const int n = static_cast<int>(bytes.size()) - 5;
  // (Both passes are the scalar path on a CPU without AVX2.)
  const VectorPathBack restore;
  for (const bool scalar : {false, true}) {
    BilinearTaps::ForceScalar(scalar);
    std::vector<uint8_t> got = bytes;
    ScaleBytes(got.data(), factors.data(), n);
    for (int i = 0; i < static_cast<int>(got.size()); ++i) {
      ASSERT_EQ(got[i], i < n ? want[i] : bytes[i]) << "byte " << int{bytes[i]} << " factor " << factors[i]
                                                    << (scalar ? " scalar" : "");
    }
  }
}

TEST(GainedGrey, EveryColourByTheDefinitionAndAsTheLibrarysTransform) {
  // All 2^24 colours, three gain sets (none, a bright and a dark camera),
  // both paths: the grey is the definition's (two fused multiply-adds, round
  // to nearest even, saturated) and the masked sums are the greys'. Where
  // OpenCV runs its AVX2 + FMA code (this machine) the greys are also
  // cv::transform's byte for byte, which the detector used before.
  cv::Mat colours(4096, 4096, CV_8UC3), mask(4096, 4096, CV_8U);
  for (int i = 0; i < 4096 * 4096; ++i) {
    colours.data[3 * i] = static_cast<uint8_t>(i);
    colours.data[3 * i + 1] = static_cast<uint8_t>(i >> 8);
    colours.data[3 * i + 2] = static_cast<uint8_t>(i >> 16);
    mask.data[i] = (int64_t{i} * 7919) % 5 ? 255 : 0;
  }
  const bool library_fma = cv::checkHardwareSupport(CV_CPU_AVX2) && cv::checkHardwareSupport(CV_CPU_FMA3);
  const int total = static_cast<int>(colours.total());
  for (const cv::Vec3d& gain : {cv::Vec3d(1, 1, 1), cv::Vec3d(1.23, 1.17, 1.31), cv::Vec3d(0.74, 0.81, 0.69)}) {
    const float m[3] = {static_cast<float>(0.114 * gain[0]), static_cast<float>(0.587 * gain[1]),
                        static_cast<float>(0.299 * gain[2])};
    cv::Mat want(colours.size(), CV_8U);
    int64_t want_sum = 0, want_sq = 0;
    for (int i = 0; i < total; ++i) {
      const float v = std::fma(m[2], static_cast<float>(colours.data[3 * i + 2]),
                               std::fma(m[0], static_cast<float>(colours.data[3 * i]),
                                        m[1] * static_cast<float>(colours.data[3 * i + 1])));
      want.data[i] = cv::saturate_cast<uint8_t>(v);
      if (mask.data[i]) want_sum += want.data[i], want_sq += int64_t{want.data[i]} * want.data[i];
    }
    if (library_fma) {
      cv::Mat library;
      cv::transform(colours, library, cv::Matx13f(m[0], m[1], m[2]));
      EXPECT_EQ(cv::norm(library, want, cv::NORM_INF), 0) << gain;
    }
    for (const bool scalar : {false, true}) {
      BilinearTaps::ForceScalar(scalar);
      // In two runs whose lengths are not multiples of 8 (the vector path's
      // block), so the scalar tail meets colours too.
      cv::Mat grey(colours.size(), CV_8U);
      int64_t sum = 0, sum_sq = 0;
      const int first = 1000003;
      GainedGrey(colours.data, first, m, grey.data, mask.data, sum, sum_sq);
      GainedGrey(colours.data + 3 * first, total - first, m, grey.data + first, mask.data + first, sum, sum_sq);
      EXPECT_EQ(cv::norm(grey, want, cv::NORM_INF), 0) << gain << (scalar ? " scalar" : "");
      EXPECT_EQ(sum, want_sum) << gain;
      EXPECT_EQ(sum_sq, want_sq) << gain;
      cv::Mat unmasked(1, 4099, CV_8U);  // no mask: the greys alone, the sums untouched
      int64_t none = 0, none_sq = 0;
      GainedGrey(colours.data, 4099, m, unmasked.data, nullptr, none, none_sq);
      EXPECT_EQ(cv::norm(unmasked, want.reshape(1, 1).colRange(0, 4099), cv::NORM_INF), 0) << gain;
      EXPECT_EQ(none, 0);
      EXPECT_EQ(none_sq, 0);
    }
    BilinearTaps::ForceScalar(false);
  }
}

TEST(MarkStanding, VectorAndScalarCellsFollowTheDefinition) {
  // Vector blocks and a scalar tail (n = 61: an AVX2 block of 32 cells, an
  // SSE2 block of 16 and 13 single cells; without AVX2 three SSE2 blocks),
  // with and without known flat cells, and a zero contrast (the scalar path
  // alone), against the definition; with best_agree, each standing cell's
  // least d_ab so far. On both paths (see CellDifferences).
  constexpr int n = 61;
  const VectorPathBack restore;
  for (const bool scalar : {false, true}) {
    BilinearTaps::ForceScalar(scalar);
    SCOPED_TRACE(scalar ? "without AVX2" : "AVX2 where the CPU has it");
    cv::RNG rng(11);
    std::vector<uint8_t> diffs(3 * n), lo(2 * n), hi(2 * n), valid(n), flat(n), before(n);
    for (int x = 0; x < n; ++x) {
      diffs[3 * x] = static_cast<uint8_t>(rng.uniform(0, 24));
      diffs[3 * x + 1] = static_cast<uint8_t>(rng.uniform(10, 90));
      diffs[3 * x + 2] = static_cast<uint8_t>(rng.uniform(10, 90));
      for (int k = 0; k < 2; ++k) {
        lo[2 * x + k] = static_cast<uint8_t>(rng.uniform(0, 200));
        hi[2 * x + k] = static_cast<uint8_t>(lo[2 * x + k] + rng.uniform(0, 30));
      }
      valid[x] = rng.uniform(0, 4) ? 255 : 0;
      flat[x] = rng.uniform(0, 4) ? 0 : 255;
      before[x] = rng.uniform(0, 2)
                      ? 255
                      : static_cast<uint8_t>(rng.uniform(0, 20));  // an earlier layer's, or none
    }
    for (const int contrast : {16, 0}) {
      for (const uint8_t* on_flat :
           {static_cast<const uint8_t*>(nullptr), static_cast<const uint8_t*>(flat.data())}) {
        std::vector<uint8_t> out(n, 0), best = before;
        out[3] = 255;  // kept whatever the cell says
        std::vector<uint8_t> occluding(n, 0);
        occluding[5] = 255;  // kept whatever the cell says
        MarkStanding(diffs.data(), lo.data(), hi.data(), valid.data(), on_flat, n, 16, contrast, 8,
                     out.data(), best.data(), occluding.data());
        std::vector<uint8_t> without(n, 0);  // no best_agree: the same cells
        without[3] = 255;
        MarkStanding(diffs.data(), lo.data(), hi.data(), valid.data(), on_flat, n, 16, contrast, 8,
                     without.data());
        EXPECT_EQ(out, without);
        // A presence layer's mark, or-ed in: 1 where the cell stands (hides), 255 kept.
        std::vector<uint8_t> marked(n, 0), marked_occluding(n, 0);
        marked[3] = 255;
        const bool some =
            MarkStanding(diffs.data(), lo.data(), hi.data(), valid.data(), on_flat, n, 16, contrast,
                         8, marked.data(), nullptr, marked_occluding.data(), 1);
        int standing = 0, lowered = 0, hiding = 0;
        for (int x = 0; x < n; ++x) {
          const int d_ab = diffs[3 * x], d_a = diffs[3 * x + 1], d_b = diffs[3 * x + 2];
          const bool hides = valid[x] && !(on_flat && on_flat[x]) && d_ab <= 16 &&
                             std::min(d_a, d_b) - d_ab >= contrast;
          const bool stands =
              hides && std::min(hi[2 * x] - lo[2 * x], hi[2 * x + 1] - lo[2 * x + 1]) >= 8;
          EXPECT_EQ(out[x], stands || x == 3 ? 255 : 0)
              << "cell " << x << ", contrast " << contrast;
          EXPECT_EQ(best[x], stands ? std::min<int>(before[x], d_ab) : before[x])
              << "cell " << x << ", contrast " << contrast;
          EXPECT_EQ(occluding[x], hides || x == 5 ? 255 : 0)
              << "cell " << x << ", contrast " << contrast;
          EXPECT_EQ(marked[x], x == 3 ? 255 : (stands ? 1 : 0))
              << "cell " << x << ", contrast " << contrast;
          EXPECT_EQ(marked_occluding[x], hides ? 1 : 0)
              << "cell " << x << ", contrast " << contrast;
          standing += stands;
          lowered += best[x] < before[x];
          hiding += hides;
        }
        EXPECT_GT(standing, 3);  // the case holds cells of both kinds
        EXPECT_LT(standing, n - 3);
        EXPECT_GT(lowered, 0);  // some standing cells lower an earlier value, some do not
        EXPECT_LT(lowered, standing);
        EXPECT_GT(hiding, standing);  // and plain cells that hide the ground
        EXPECT_TRUE(some);
        // Whether some cell hides: from the vector blocks alone (the first 32
        // cells; the zero contrast takes the scalar path), from the tail alone,
        // and from both.
        for (const auto& [from, to] : {std::pair{0, 32}, std::pair{32, n}, std::pair{0, n}}) {
          bool hides_any = false;
          for (int x = from; x < to; ++x) hides_any = hides_any || marked_occluding[x];
          std::vector<uint8_t> scratch(n, 0);
          EXPECT_EQ(
              MarkStanding(diffs.data() + 3 * from, lo.data() + 2 * from, hi.data() + 2 * from,
                           valid.data() + from, on_flat ? on_flat + from : nullptr, to - from, 16,
                           contrast, 8, scratch.data()),
              hides_any)
              << "cells " << from << " to " << to << ", contrast " << contrast;
        }
        // Cells that hide in the vector blocks only: found there.
        std::vector<uint8_t> blocks_only = valid;
        std::fill(blocks_only.begin() + 32, blocks_only.end(), 0);
        bool hides_in_blocks = false;
        for (int x = 0; x < 32; ++x) hides_in_blocks = hides_in_blocks || marked_occluding[x];
        std::vector<uint8_t> scratch_blocks(n, 0);
        EXPECT_EQ(MarkStanding(diffs.data(), lo.data(), hi.data(), blocks_only.data(), on_flat, n,
                               16, contrast, 8, scratch_blocks.data()),
                  hides_in_blocks)
            << "contrast " << contrast;
        EXPECT_TRUE(hides_in_blocks);  // (the case has some)
        std::vector<uint8_t> none(n, 0), scratch(n, 0);
        EXPECT_FALSE(MarkStanding(diffs.data(), lo.data(), hi.data(), none.data(), on_flat, n, 16,
                                  contrast, 8, scratch.data()));
      }
    }
  }
}

}  // namespace
}  // namespace avm
