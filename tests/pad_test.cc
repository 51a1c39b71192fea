// Pad alignment on rendered top views of the generated pad at known poses.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/ground_projector.h"
#include "core/pad/pad_aligner.h"
#include "core/pipeline/pipeline.h"
#include "sim/render/renderer.h"
#include "sim/scenario/scenario.h"
#include "sim/scene/world.h"

namespace avm {
namespace {

namespace fs = std::filesystem;
constexpr double kDeg = M_PI / 180.0;

sim::GlContext& Context() {
  static std::unique_ptr<sim::GlContext> context = sim::CreateOsMesaContext();
  return *context;
}

// A scene of the given scenario JSON, rendered in the shared context.
sim::Scenario WriteAndLoad(const std::string& name, const nlohmann::json& j) {
  const fs::path path = fs::temp_directory_path() / ("avm_pad_" + name + ".json");
  std::ofstream(path) << j.dump();
  return sim::LoadScenario(path.string());
}
struct Scene {
  Scene(const std::string& name, const nlohmann::json& j)
      : s(WriteAndLoad(name, j)), world(sim::BuildWorld(s)),
        renderer(Context(), world, s.rig, s.lighting, sim::RendererOptions::From(s.render)) {}
  sim::Scenario s;
  sim::World world;
  sim::Renderer renderer;
};

struct PadCase {
  std::string name;
  double x_m, y_m, yaw_deg;
  std::string ground;
  friend void PrintTo(const PadCase& c, std::ostream* os) { *os << c.name; }
};

class PadPose : public testing::TestWithParam<PadCase> {};

TEST_P(PadPose, FoundWhereItIs) {
  const PadCase& c = GetParam();
  const nlohmann::json j = {
      {"ego_body", {{"visible", false}}},
      {"ground", {{"material", c.ground}}},
      {"objects", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/charging_pad.gltf"},
                    {"pose", {{"x_m", c.x_m}, {"y_m", c.y_m}, {"yaw_deg", c.yaw_deg}}}}}}};
  Scene scene(c.name, j);
  const sim::Scenario& s = scene.s;
  sim::Renderer& renderer = scene.renderer;
  const BevGeometry bev = DefaultBev(s.rig);
  const sim::TopView top = renderer.RenderTopView(bev, Eigen::Isometry3d::Identity(), 0.0, true);
  const Eigen::Vector2d coil(1.4, 0.0), centre(1.35, 0.0);
  PadAligner aligner(bev, coil, centre);
  const PadResult r = aligner.Find(top.bgr, cv::Mat());
  ASSERT_EQ(r.status, StageStatus::kOk) << r.reason;
  // Measured 0.5-0.8 mm (2.6-3.6 mm with an anti-aliased template; the issue's bar is 10 mm).
  EXPECT_LT((r.centre_m - Eigen::Vector2d(c.x_m, c.y_m)).norm(), 0.002) << r.centre_m.transpose();
  EXPECT_LT(std::abs(std::remainder(r.yaw_rad - c.yaw_deg * kDeg, 2 * M_PI)), 0.2 * kDeg) << r.yaw_rad / kDeg;
  EXPECT_NEAR(r.longitudinal_m, c.x_m - coil.x(), 0.005);
  EXPECT_NEAR(r.lateral_m, c.y_m - coil.y(), 0.005);
  // Found again from the last position (the tracking window).
  const PadResult again = aligner.Find(top.bgr, cv::Mat());
  EXPECT_EQ(again.status, StageStatus::kOk);
  EXPECT_LT((again.centre_m - r.centre_m).norm(), 1e-4);
}

INSTANTIATE_TEST_SUITE_P(
    Poses, PadPose,
    testing::Values(PadCase{"ahead", 3.0, 0.2, 0.0, "asphalt"}, PadCase{"turned", 2.2, -0.8, 37.0, "asphalt"},
                    PadCase{"backwards", 1.0, 0.5, 180.0, "concrete"}, PadCase{"brick", 1.6, 1.1, -95.0, "brick"},
                    PadCase{"epoxy", 0.5, -0.3, 12.0, "epoxy"}),
    [](const testing::TestParamInfo<PadCase>& param_info) { return param_info.param.name; });

// The pad's top stands 4.5 cm up, so the BEV, which projects it onto the ground
// along the front camera's rays, shows it pushed away from that camera (about
// 6 cm here); the pipeline knows which camera saw it and undoes that.
TEST(Pad, ParallaxOfTheTopUndoneInTheLiveView) {
  const double x = 4.45, y = 0.25, yaw_deg = 8;  // 0.8 m ahead of the front bumper
  const nlohmann::json j = {
      {"ego_body", {{"visible", false}}},
      {"ground", {{"material", "asphalt"}}},
      {"objects", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/charging_pad.gltf"},
                    {"pose", {{"x_m", x}, {"y_m", y}, {"yaw_deg", yaw_deg}}}}}}};
  Scene scene("parallax", j);
  const sim::Scenario& s = scene.s;
  sim::Renderer& renderer = scene.renderer;
  const auto cams = renderer.RenderRig(Eigen::Isometry3d::Identity(), 0.0);
  FrameInput input;
  for (CameraId id : kAllCameras) input.images[Index(id)] = cams[Index(id)].bgr;
  const BevRig rig = MakeBevRig(s.rig);
  ASSERT_TRUE(rig.receiver_coil_m);
  const BevGeometry bev = DefaultBev(s.rig);
  Pipeline pipeline(rig, bev, PipelineOptions{});
  const FrameResult r = pipeline.Process(input);
  ASSERT_EQ(r.pad.status, StageStatus::kOk) << r.pad.reason;
  const Eigen::Vector2d truth(x, y);  // measured: seen 61 mm off, corrected 0.5 mm
  const Eigen::Vector2d seen = r.pad.centre_m - r.pad.parallax_m;  // where the BEV shows it
  EXPECT_GT((seen - truth).norm(), 0.04) << seen.transpose();
  EXPECT_GT((seen - truth).dot(truth - rig.cameras[Index(CameraId::kFront)]->Centre()->head<2>()), 0);  // away from the camera
  // Measured 3.1 mm.
  EXPECT_LT((r.pad.centre_m - truth).norm(), 0.005) << r.pad.centre_m.transpose();
  std::printf("pad seen %.1f mm off, corrected %.1f mm off\n", 1000 * (seen - truth).norm(), 1000 * (r.pad.centre_m - truth).norm());
  EXPECT_LT(std::abs(std::remainder(r.pad.yaw_rad - yaw_deg * kDeg, 2 * M_PI)), 0.3 * kDeg) << r.pad.yaw_rad / kDeg;
}

// Every pad in a window, for the near-obstacle detector (which must not take
// their tops' edges for obstacles).
TEST(Pad, FindAllFindsEveryPad) {
  const nlohmann::json j = {
      {"ego_body", {{"visible", false}}},
      {"ground", {{"material", "asphalt"}}},
      {"objects", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/charging_pad.gltf"},
                    {"pose", {{"x_m", 4.2}, {"y_m", 1.6}, {"yaw_deg", 20}}}},
                   {{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/charging_pad.gltf"},
                    {"pose", {{"x_m", -1.8}, {"y_m", -1.4}, {"yaw_deg", 90}}}}}}};
  Scene scene("two", j);
  const sim::Scenario& s = scene.s;
  sim::Renderer& renderer = scene.renderer;
  const BevGeometry bev = DefaultBev(s.rig);
  const sim::TopView top = renderer.RenderTopView(bev, Eigen::Isometry3d::Identity(), 0.0, true);
  const PadAligner aligner(bev, {1.4, 0.0}, {1.35, 0.0});
  const std::vector<PadResult> pads = aligner.FindAll(top.bgr, cv::Mat(), cv::Rect(cv::Point(0, 0), bev.size()));
  ASSERT_EQ(pads.size(), 2u);
  for (const Eigen::Vector2d& truth : {Eigen::Vector2d(4.2, 1.6), Eigen::Vector2d(-1.8, -1.4)}) {
    double nearest = 1e9;
    for (const PadResult& p : pads) nearest = std::min(nearest, (p.centre_m - truth).norm());
    EXPECT_LT(nearest, 0.002) << truth.transpose();
  }
  EXPECT_TRUE(aligner.FindAll(top.bgr, cv::Mat(), cv::Rect(400, 400, 100, 100)).empty());  // none there
}

// A scene's four camera frames at the origin stitched on `geometry`, and the
// camera that dominates each BEV point as its observer (the pipeline's, at
// rest).
struct LiveBev {
  LiveBev(Scene& scene, const BevGeometry& geometry) : bev(geometry), rig(MakeBevRig(scene.s.rig)), stitcher(rig, bev) {
    const auto cams = scene.renderer.RenderRig(Eigen::Isometry3d::Identity(), 0.0);
    std::array<cv::Mat, 4> images;
    for (CameraId id : kAllCameras) images[Index(id)] = cams[Index(id)].bgr;
    frame = stitcher.Stitch(images);
  }
  ObserverLookup Observer() const {  // (valid while this LiveBev is)
    return [this](const Eigen::Vector2d& g) -> std::optional<Eigen::Vector3d> {
      const Eigen::Vector2d p = bev.PixelFromVehicle(g);
      const cv::Point q(cvRound(p.x()), cvRound(p.y()));
      if (!cv::Rect(cv::Point(0, 0), bev.size()).contains(q)) return std::nullopt;
      const int cam = stitcher.dominant_camera().at<uint8_t>(q);
      if (cam >= 4 || !rig.cameras[cam]) return std::nullopt;
      return rig.cameras[cam]->Centre();
    };
  }
  // The pads an aligner finds in the window of 2 half + 1 px around `at`, their
  // top's parallax undone through Observer().
  std::vector<PadResult> PadsAround(const Eigen::Vector2d& at, int half, const PadOptions& options = {}) const {
    const PadAligner aligner(bev, {1.4, 0.0}, {1.35, 0.0}, options);
    const Eigen::Vector2d px = bev.PixelFromVehicle(at);
    const cv::Rect window(cvRound(px.x()) - half, cvRound(px.y()) - half, 2 * half + 1, 2 * half + 1);
    std::vector<PadResult> pads = aligner.FindAll(frame.bgr, frame.unknown, window);
    for (PadResult& p : pads) aligner.UndoParallax(p, Observer());
    return pads;
  }
  BevGeometry bev;
  BevRig rig;
  BevStitcher stitcher;
  BevFrame frame;
};

// In a corner of the live BEV the two cameras' views of the pad's raised top
// blend a few centimetres apart, and its light field's outline is ragged: 0.4
// m from the front-left corner it fills 0.69 of its rectangle here, 0.65-0.68
// in nod_charging_pad's first frames (camera noise; 55 x 52 px for 54 x 44).
// Such a candidate still goes to the fit, which verifies it. With a fill of
// 0.8 asked for, the pad went unfound there and its top's edges were taken
// for an obstacle.
TEST(Pad, FindAllFindsAPadGhostedInACorner) {
  const double x = 4.0, y = 1.5;
  const nlohmann::json j = {
      {"ground", {{"material", "asphalt"}}},
      {"objects", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/charging_pad.gltf"},
                    {"pose", {{"x_m", x}, {"y_m", y}}}}}}};
  Scene scene("corner", j);
  const LiveBev live(scene, DefaultBev(scene.s.rig));
  const std::vector<PadResult> pads = live.PadsAround({x, y}, 60);
  ASSERT_EQ(pads.size(), 1u);
  // Its top's parallax undone (the BEV shows it 8.6 cm out from the cameras),
  // through the camera that dominates each point: measured 16 mm off, well
  // inside the 6 cm the pipeline grows a flat footprint by.
  EXPECT_LT((pads[0].centre_m - Eigen::Vector2d(x, y)).norm(), 0.03) << pads[0].centre_m.transpose();
  PadOptions strict;
  strict.candidate_fill = 0.8;
  EXPECT_TRUE(live.PadsAround({x, y}, 60, strict).empty()) << "the pad no longer looks ghosted here: this test no longer tests the fill";
}

// Far out, where two cameras' views of the raised top blend, the pad is blurred
// and doubled, and its dark ring cuts the light field into pieces that fill
// too little of their rectangle: generated scenario 115 of seed 7 (cement, CI
// size, a 2 cm BEV) at frame 12, the pad 4.2-5 m ahead and 1.3-2 m left, its
// pieces 23-28 x 17 px filling 29-41 % against a 27 x 22 px field. Found there
// only from the light patches with the ring's gap closed
// (PadOptions::bridge_m); then the fit puts it where it is, the arrow's end
// ahead (measured 6 mm and 0.17 degrees off, its top's parallax undone).
TEST(Pad, FindAllFindsAFarPadWhoseRingCutsItsLightField) {
  const double x = 4.61, y = 1.63, yaw_deg = 25.0;
  const nlohmann::json j = {
      {"ground", {{"material", "cement"}}},
      {"render", {{"resolution_scale", 0.5}}},
      {"objects", {{{"asset", std::string(AVM_SOURCE_DIR) + "/scenes/assets/charging_pad.gltf"},
                    {"pose", {{"x_m", x}, {"y_m", y}, {"yaw_deg", yaw_deg}}}}}}};
  Scene scene("far", j);
  const BevGeometry full = DefaultBev(scene.s.rig);
  const LiveBev live(scene, BevGeometry::Centred(0.5 * (full.x_min_m + full.x_max_m), 0.0, 10.0, 0.02));
  const std::vector<PadResult> pads = live.PadsAround({x, y}, 40);
  ASSERT_EQ(pads.size(), 1u);
  EXPECT_LT((pads[0].centre_m - Eigen::Vector2d(x, y)).norm(), 0.03) << pads[0].centre_m.transpose();
  EXPECT_LT(std::abs(std::remainder(pads[0].yaw_rad - yaw_deg * kDeg, 2 * M_PI)), 1 * kDeg) << pads[0].yaw_rad / kDeg;
  PadOptions unbridged;
  unbridged.bridge_m = 0;
  EXPECT_TRUE(live.PadsAround({x, y}, 40, unbridged).empty()) << "the ring no longer cuts the field here: this test no longer tests the bridge";
}

TEST(Pad, NoPadIsUnavailableNotGarbage) {
  Scene scene("none", nlohmann::json::parse(R"({"ego_body": {"visible": false}, "ground": {"material": "parking_lot"}})"));
  const sim::Scenario& s = scene.s;
  sim::Renderer& renderer = scene.renderer;
  const BevGeometry bev = DefaultBev(s.rig);
  PadAligner aligner(bev, {1.4, 0.0}, {1.35, 0.0});
  const PadResult r = aligner.Find(renderer.RenderTopView(bev, Eigen::Isometry3d::Identity(), 0.0, true).bgr, cv::Mat());
  EXPECT_EQ(r.status, StageStatus::kUnavailable);
  EXPECT_EQ(r.reason, "no pad in view");
}

TEST(Pad, GuidanceAndVerdict) {
  EXPECT_EQ(PadAligner::Guidance(0.42, 0.06, false), "0.42 m forward, 0.06 m left");
  EXPECT_EQ(PadAligner::Guidance(-0.1, -0.2, false), "0.10 m back, 0.20 m right");
  EXPECT_EQ(PadAligner::Guidance(0.01, 0.0, true), "aligned");
  const BevGeometry bev = BevGeometry::Centred(1.35, 0, 10, 0.01);
  PadAligner aligner(bev, {1.4, 0.0}, {1.35, 0.0});
  PadResult r;
  r.centre_m = {1.43, -0.02};
  r.yaw_rad = M_PI + 1 * kDeg;  // a pad the other way round is aligned all the same
  aligner.Offsets(r);
  EXPECT_TRUE(r.aligned);
  r.centre_m = {1.4, 0.15};
  aligner.Offsets(r);
  EXPECT_FALSE(r.aligned);
  EXPECT_EQ(r.guidance, "0.00 m forward, 0.15 m left");
  PadOptions bad;
  bad.tolerance_lateral_m = 0;
  EXPECT_THROW(PadAligner(bev, {1.4, 0.0}, {1.35, 0.0}, bad), std::invalid_argument);
  for (double bridge : {-0.1, std::numeric_limits<double>::quiet_NaN()}) {
    PadOptions bad_bridge;
    bad_bridge.bridge_m = bridge;
    EXPECT_THROW(PadAligner(bev, {1.4, 0.0}, {1.35, 0.0}, bad_bridge), std::invalid_argument) << bridge;
  }
}

}  // namespace
}  // namespace avm
