// Scenario loading: the shipped scenarios load; each kind of mistake gets its own message.
#include <filesystem>
#include <fstream>
#include <set>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "sim/scenario/generator.h"
#include "sim/scenario/scenario.h"

namespace avm::sim {
namespace {

namespace fs = std::filesystem;

std::string Scenes() { return std::string(AVM_SOURCE_DIR) + "/scenes"; }

TEST(Scenario, ShippedScenariosLoad) {
  std::vector<std::string> files = {Scenes() + "/default.json", Scenes() + "/calibration_checkerboard.json"};
  for (const char* dir : {"/suite", "/known_failures", "/nod", "/nod_stress", "/motion_stress", "/from_sweeps", "/faults"}) {
    for (const auto& entry : fs::directory_iterator(Scenes() + dir)) files.push_back(entry.path().string());
  }
  for (const std::string& file : files) {
    const Scenario s = LoadScenario(file);
    EXPECT_GT(s.FrameCount(), 1) << file;
    EXPECT_NO_THROW(s.rig.Check()) << file;
  }
}

TEST(Generator, SameSeedSameScenariosAndEveryOneLoads) {
  const fs::path dir = fs::temp_directory_path() / "avm_generated";
  fs::create_directories(dir);
  const std::string assets = fs::relative(Scenes() + "/assets", dir).generic_string();
  const auto a = GenerateScenarios(5, 40, assets), b = GenerateScenarios(5, 40, assets), c = GenerateScenarios(6, 40, assets);
  ASSERT_EQ(a.size(), 40u);
  std::set<std::string> kinds;
  int differ = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].json.dump(), b[i].json.dump()) << i;
    differ += a[i].json.dump() != c[i].json.dump();
    kinds.insert(a[i].klass);
    const fs::path file = dir / (a[i].name + ".json");
    std::ofstream(file) << a[i].json.dump(2);
    const Scenario s = LoadScenario(file.string());
    EXPECT_GT(s.FrameCount(), 20) << file;
    EXPECT_EQ(s.render.resolution_scale, 0.5);
  }
  EXPECT_EQ(differ, 40);
  EXPECT_GT(kinds.size(), 20u);  // a spread of classes, not one scene forty times
}

TEST(Scenario, FaultsAreValidated) {
  const fs::path path = fs::temp_directory_path() / "avm_faults.json";
  auto message = [&](const std::string& faults) {
    std::ofstream(path) << R"({"faults": )" << faults << "}";
    try {
      LoadScenario(path.string());
    } catch (const std::exception& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_THAT(message(R"([{"type": "black", "camera": "left", "from_s": 1, "to_s": 2}])"), ::testing::Eq("accepted"));
  EXPECT_THAT(message(R"([{"type": "smoke", "camera": "left"}])"), ::testing::HasSubstr("$.faults[0].type"));
  EXPECT_THAT(message(R"([{"type": "black"}])"), ::testing::HasSubstr("needs a camera"));
  EXPECT_THAT(message(R"([{"type": "black", "camera": "roof"}])"), ::testing::HasSubstr("\"roof\" is not one of"));
  EXPECT_THAT(message(R"([{"type": "drop", "from_s": 2, "to_s": 1}])"), ::testing::HasSubstr("to_s"));
  EXPECT_THAT(message(R"([{"type": "calibration_yaw", "camera": "front", "deg": 30}])"), ::testing::HasSubstr("deg"));
  EXPECT_THAT(message(R"([{"type": "noise", "sigma": 5, "colour": 1}])"), ::testing::HasSubstr("colour"));
}

TEST(Scenario, ResolutionScaleScalesTheRig) {
  const fs::path path = fs::temp_directory_path() / "avm_scale.json";
  std::ofstream(path) << R"({"render": {"resolution_scale": 0.5}, "duration_s": 1})";
  const Scenario s = LoadScenario(path.string());
  EXPECT_EQ(s.rig.camera(CameraId::kFront).lens.width, 640);
  EXPECT_EQ(s.FrameCount(), 11);
}

struct BadScenarioCase {
  std::string name;
  std::string json;
  std::string message;  // expected after "<file>: "
  friend void PrintTo(const BadScenarioCase& c, std::ostream* os) { *os << c.name; }
};

class BadScenario : public testing::TestWithParam<BadScenarioCase> {};

TEST_P(BadScenario, NamesFileAndJsonPath) {
  const BadScenarioCase& c = GetParam();
  // Written next to the shipped scenes' assets folder so relative asset paths resolve.
  const fs::path path = fs::temp_directory_path() / ("avm_bad_" + c.name + ".json");
  std::ofstream(path) << c.json;
  EXPECT_THAT([&] { LoadScenario(path.string()); },
              testing::ThrowsMessage<ScenarioError>(testing::HasSubstr(path.string() + ": " + c.message)));
}

INSTANTIATE_TEST_SUITE_P(
    Cases, BadScenario,
    testing::Values(
        BadScenarioCase{"syntax", R"({"name": "x",)", "not valid JSON"},
        BadScenarioCase{"not_object", R"([1, 2])", "$: expected an object, got an array"},
        BadScenarioCase{"unknown_top_key", R"({"nmae": "x"})", "$.nmae: unknown key"},
        BadScenarioCase{"unknown_nested_key", R"({"objects": [{"shape": "box", "size_m": [1, 1, 1], "colour": [1, 0, 0]}]})",
                        "$.objects[0].colour: unknown key"},
        BadScenarioCase{"wrong_type", R"({"frame_rate_hz": "fast"})", "$.frame_rate_hz: expected a number, got a string \"fast\""},
        BadScenarioCase{"negative", R"({"frame_rate_hz": -5})", "$.frame_rate_hz: must be > 0"},
        BadScenarioCase{"missing_asset", R"({"objects": [{"asset": "nowhere/cone.gltf"}]})", "$.objects[0].asset: asset file not found"},
        BadScenarioCase{"no_shape", R"({"objects": [{"pose": {"x_m": 1}}]})", "$.objects[0]: object needs \"asset\" or \"shape\""},
        BadScenarioCase{"bad_shape", R"({"objects": [{"shape": "teapot"}]})", "$.objects[0].shape: unknown shape \"teapot\""},
        BadScenarioCase{"array_length", R"({"objects": [{"shape": "box", "size_m": [1, 1]}]})",
                        "$.objects[0].size_m: expected an array of 3 numbers, got 2 elements"},
        BadScenarioCase{"colour_range", R"({"objects": [{"shape": "sphere", "color_rgb": [2, 0, 0]}]})",
                        "$.objects[0].color_rgb: colour components must be in [0, 1]"},
        BadScenarioCase{"duplicate_id", R"({"objects": [{"shape": "sphere", "id": 3}, {"shape": "sphere", "id": 3}]})",
                        "$.objects[1].id: duplicate id 3"},
        BadScenarioCase{"id_range", R"({"objects": [{"shape": "sphere", "id": 70000}]})", "$.objects[0].id: must be in [1, 65533]"},
        BadScenarioCase{"keyframe_order",
                        R"({"objects": [{"shape": "sphere", "keyframes": [{"t_s": 1, "pose": {}}, {"t_s": 0.5, "pose": {}}]}]})",
                        "$.objects[0].keyframes[1].t_s: keyframe times must increase"},
        BadScenarioCase{"pose_and_keyframes", R"({"objects": [{"shape": "sphere", "pose": {}, "keyframes": []}]})",
                        "$.objects[0]: give either \"pose\" or \"keyframes\""},
        BadScenarioCase{"pose_key", R"({"objects": [{"shape": "sphere", "pose": {"yaw": 3}}]})", "$.objects[0].pose.yaw: unknown key"},
        BadScenarioCase{"segment_type", R"({"trajectory": {"segments": [{"type": "loop"}]}})",
                        "$.trajectory.segments[0].type: unknown segment type \"loop\""},
        BadScenarioCase{"segment_missing", R"({"trajectory": {"segments": [{"type": "arc", "radius_m": 5, "speed_mps": 1}]}})",
                        "$.trajectory.segments[0].turn_deg: missing required key"},
        BadScenarioCase{"segment_key", R"({"trajectory": {"segments": [{"type": "stop", "duration_s": 1, "speed_mps": 2}]}})",
                        "$.trajectory.segments[0].speed_mps: unknown key"},
        BadScenarioCase{"rig_file", R"({"rig": "no_such_rig.yaml"})", "$.rig: "},
        BadScenarioCase{"ground_material", R"({"ground": {"material": "lava"}})", "$.ground.material: unknown material \"lava\""},
        BadScenarioCase{"render_range", R"({"render": {"cube_face_px": 100000}})", "$.render.cube_face_px: must be in [0, 4096]"},
        BadScenarioCase{"sun", R"({"lighting": {"sun_elevation_deg": -10}})", "$.lighting.sun_elevation_deg: must be in (0, 90]"},
        BadScenarioCase{"integer", R"({"seed": 1.5})", "$.seed: expected an integer"},
        BadScenarioCase{"paint_on_shape", R"({"objects": [{"shape": "box", "size_m": [1, 1, 1], "paint_rgb": [1, 0, 0]}]})",
                        "$.objects[0].paint_rgb: only assets have paint"},
        BadScenarioCase{"effects_noise", R"({"camera_effects": {"noise_sigma": -1}})", "$.camera_effects.noise_sigma: must be in [0, 64] DN"},
        BadScenarioCase{"effects_camera", R"({"camera_effects": {"left": {"jpeg_quality": 101}}})",
                        "$.camera_effects.left.jpeg_quality: must be in [0, 100]"},
        BadScenarioCase{"effects_key", R"({"camera_effects": {"middle": {}}})", "$.camera_effects.middle: unknown key"},
        BadScenarioCase{"effects_wb", R"({"camera_effects": {"wb_gain_rgb": [1, 0, 1]}})", "$.camera_effects.wb_gain_rgb: gains must be in (0, 4]"},
        BadScenarioCase{"bounce_range", R"({"bounce": {"pitch_deg": 12}})", "$.bounce.pitch_deg: must be within +-5 degrees"},
        BadScenarioCase{"load_range", R"({"load": {"sink_m": 0.5}})", "$.load.sink_m: must be within +-0.15 m"},
        BadScenarioCase{"load_key", R"({"load": {"yaw_deg": 1}})", "$.load.yaw_deg: unknown key"},
        BadScenarioCase{"ego_key", R"({"ego_body": {"colour": [1, 1, 1]}})", "$.ego_body.colour: unknown key"},
        BadScenarioCase{"shadows_type", R"({"lighting": {"shadows": 1}})", "$.lighting.shadows: expected"}),
    [](const testing::TestParamInfo<BadScenarioCase>& param_info) { return param_info.param.name; });

TEST(Scenario, MissingFileIsAnError) {
  EXPECT_THAT([] { LoadScenario("/nonexistent/scene.json"); },
              testing::ThrowsMessage<ScenarioError>(testing::HasSubstr("/nonexistent/scene.json: cannot open file")));
}

}  // namespace
}  // namespace avm::sim
