// Rig file round trip and one message per kind of mistake.
#include <filesystem>
#include <fstream>
#include <regex>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/camera/rig.h"

namespace avm {
namespace {

namespace fs = std::filesystem;

std::string TempPath(const std::string& name) {
  return (fs::temp_directory_path() / ("avm_rig_test_" + name)).string();
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

TEST(Rig, DefaultRigIsValidAndLooksDown) {
  const Rig rig = DefaultRig();
  EXPECT_NO_THROW(rig.Check());
  for (const RigCamera& cam : rig.cameras) {
    const Eigen::Vector3d axis = cam.vehicle_from_camera.linear().col(2);
    EXPECT_LT(axis.z(), -0.3);  // pitched down
    EXPECT_NEAR(cam.vehicle_from_camera.linear().determinant(), 1.0, 1e-12);
  }
  EXPECT_GT(rig.camera(CameraId::kFront).vehicle_from_camera.translation().x(), rig.vehicle.FrontX() - 0.1);
  EXPECT_GT(rig.camera(CameraId::kLeft).vehicle_from_camera.translation().y(), 0.0);
}

TEST(Rig, SaveLoadRoundTrip) {
  const Rig rig = DefaultRig();
  const std::string path = TempPath("roundtrip.yaml");
  SaveRig(rig, path);
  const Rig back = LoadRig(path);
  for (CameraId id : kAllCameras) {
    const auto& a = rig.camera(id);
    const auto& b = back.camera(id);
    EXPECT_DOUBLE_EQ(a.lens.fx, b.lens.fx);
    EXPECT_DOUBLE_EQ(a.lens.k3, b.lens.k3);
    EXPECT_EQ(a.lens.width, b.lens.width);
    EXPECT_NEAR(a.lens.max_theta_rad, b.lens.max_theta_rad, 1e-12);
    EXPECT_LT((a.vehicle_from_camera.matrix() - b.vehicle_from_camera.matrix()).norm(), 1e-12);
  }
  EXPECT_DOUBLE_EQ(rig.vehicle.wheelbase_m, back.vehicle.wheelbase_m);
}

struct BadRigCase {
  std::string name;
  std::string from;  // regex on the saved default rig
  std::string to;
  std::string message;  // expected substring
  friend void PrintTo(const BadRigCase& c, std::ostream* os) { *os << c.name; }
};

class BadRig : public testing::TestWithParam<BadRigCase> {};

TEST_P(BadRig, NamesFileKeyAndValue) {
  const BadRigCase& c = GetParam();
  const std::string good = TempPath(c.name + "_good.yaml");  // one per case: CTest runs them side by side
  SaveRig(DefaultRig(), good);
  const std::string text = ReadFile(good);
  const std::string bad_text = std::regex_replace(text, std::regex(c.from), c.to, std::regex_constants::format_first_only);
  ASSERT_NE(bad_text, text) << "pattern did not match: " << c.from;
  const std::string bad = TempPath(c.name + ".yaml");
  std::ofstream(bad) << bad_text;
  EXPECT_THAT([&] { LoadRig(bad); },
              testing::ThrowsMessage<std::runtime_error>(testing::AllOf(testing::HasSubstr(bad), testing::HasSubstr(c.message))));
}

INSTANTIATE_TEST_SUITE_P(
    Cases, BadRig,
    testing::Values(
        BadRigCase{"missing_camera", "\nleft:", "\nleft_typo:", "left: missing camera node"},
        BadRigCase{"matrix_data", "(front:\\n   camera_matrix: !!opencv-matrix\\n      rows: )3", "$012", "front.camera_matrix: 9 data elements for a 2x3 matrix"},
        BadRigCase{"matrix_size", "(front:\\n   camera_matrix: !!opencv-matrix\\n      rows: 3\\n      cols: 3\\n      dt: d\\n      data: \\[ 330\\., 0\\., 6\\.3950000000000000e\\+02, 0\\., 330\\.,\\n\\s+3\\.9950000000000000e\\+02, 0\\., 0\\., 1\\. \\])", "front:\n   camera_matrix: [ 330., 0., 639.5, 0., 330., 399.5 ]", "front.camera_matrix: expected a 3x3 matrix, got 2x3"},
        BadRigCase{"negative_fx", "(front:\\n   camera_matrix: !!opencv-matrix\\n      rows: 3\\n      cols: 3\\n      dt: d\\n      data: \\[ )330", "$01-330", "front.camera_matrix: fx must be > 0"},
        BadRigCase{"resolution", "data: \\[ 1280, 800 \\]", "data: [ 1280, -800 ]", "front.resolution: expected positive integers"},
        BadRigCase{"not_rotation", "(vehicle_from_camera: !!opencv-matrix\\n      rows: 4\\n      cols: 4\\n      dt: d\\n      data: \\[ )", "$012.0, ", "front.vehicle_from_camera"},
        BadRigCase{"missing_vehicle_key", "wheelbase_m", "wheel_base", "vehicle.wheelbase_m: missing"},
        BadRigCase{"fov", "fov_deg: 190\\.", "fov_deg: 400.", "front.fov_deg: must be in (0, 360]"},
        BadRigCase{"not_monotonic", "(dist_coeffs: !!opencv-matrix\\n      rows: 4\\n      cols: 1\\n      dt: d\\n      data: \\[ )2\\.9999999999999999e-02", "$01-0.9", "distortion is not monotonic"},
        BadRigCase{"syntax", "%YAML:1.0", "%YAML:1.0\n{{{[", "not valid OpenCV YAML"}),
    [](const testing::TestParamInfo<BadRigCase>& param_info) { return param_info.param.name; });

TEST(Rig, MissingFileIsAnError) {
  EXPECT_THAT([] { LoadRig("/nonexistent/rig.yaml"); },
              testing::ThrowsMessage<std::runtime_error>(testing::HasSubstr("/nonexistent/rig.yaml: (file): cannot open")));
}

}  // namespace
}  // namespace avm
