// Injected faults, closed loop: each scenario of scenes/faults/ runs through
// `avmbench run` at CI size; the pipeline must keep running, say what it cannot
// know, produce no NaN, no pose jump the fault does not explain, and be back to
// its normal error within 10 frames of the fault clearing.
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>

#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct ClipRun {
  std::vector<json> results, evaluation;
};

// `want_rc`: what `avmbench run` should exit with (1: the scenario misses a bar).
ClipRun RunScenario(const std::string& name, const std::string& flags = "", const std::string& folder = "faults",
                    int want_rc = 0) {
  // One folder per process: CTest runs these tests side by side.
  const fs::path out = fs::temp_directory_path() / ("avm_faults_test_" + std::to_string(::getpid()));
  const std::string cmd = std::string(AVM_CLI) + " run " + AVM_SOURCE_DIR + "/scenes/" + folder + "/" + name +
                          ".json --out " + out.string() + " --resolution-scale 0.5 " + flags + " > " + (out / (name + ".log")).string() + " 2>&1";
  fs::create_directories(out);
  const int rc = std::system(cmd.c_str());
  EXPECT_EQ(WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, want_rc) << cmd;
  ClipRun run;
  std::ifstream results(out / name / "results.jsonl"), evaluation(out / name / "evaluation.jsonl");
  for (std::string line; std::getline(results, line);) run.results.push_back(json::parse(line));
  for (std::string line; std::getline(evaluation, line);) run.evaluation.push_back(json::parse(line));
  EXPECT_EQ(run.results.size(), run.evaluation.size());
  return run;
}

// Every number anywhere in the value is finite.
void ExpectFinite(const json& j, const std::string& where) {
  if (j.is_number_float()) {
    EXPECT_TRUE(std::isfinite(j.get<double>())) << where;
  } else if (j.is_object()) {
    for (const auto& [k, v] : j.items()) ExpectFinite(v, where + "." + k);
  } else if (j.is_array()) {
    for (size_t i = 0; i < j.size(); ++i) ExpectFinite(j[i], where + "[" + std::to_string(i) + "]");
  }
}

const ClipRun& Baseline() {
  static const ClipRun run = RunScenario("fault_none");
  return run;
}

// The same, 12 m long, for the lens-dirt clip.
const ClipRun& LongBaseline() {
  static const ClipRun run = RunScenario("fault_none_long");
  return run;
}

// Per-frame motion errors [mm] by frame time.
std::map<long, double> MotionErrors(const ClipRun& run) {
  std::map<long, double> out;
  for (size_t i = 0; i < run.results.size(); ++i) {
    if (run.evaluation[i]["motion"].is_null()) continue;
    out[std::lround(10 * run.results[i]["t_s"].get<double>())] = run.evaluation[i]["motion"]["trans_error_mm"];
  }
  return out;
}

// The checks every fault shares; the fault clears at to_s; the motion error
// after it is compared with `baseline`, the same clip without the fault.
void ExpectSurvives(const ClipRun& run, double to_s, size_t expected_frames, const ClipRun& baseline = Baseline()) {
  ASSERT_EQ(run.results.size(), expected_frames);
  double last_pose_error = 0;
  for (size_t i = 0; i < run.results.size(); ++i) {
    const json& r = run.results[i];
    const json& e = run.evaluation[i];
    const double t = r["t_s"];
    ExpectFinite(r, "results frame " + std::to_string(i));
    ExpectFinite(e, "evaluation frame " + std::to_string(i));
    // No jump of the integrated pose: its error against truth grows by at most
    // 2 cm a frame (the car moves 15 cm a frame; a lost motion would be 15 cm).
    const double pose_error = e["pose_error_m"];
    EXPECT_LT(pose_error - last_pose_error, 0.02) << "pose jumps at t = " << t;
    last_pose_error = pose_error;
    if (t >= to_s + 1.0 - 1e-9) {  // 10 frames at 10 Hz after the fault cleared
      EXPECT_EQ(r["bev"]["status"], "ok") << "t = " << t;
      EXPECT_EQ(r["motion"]["status"], "ok") << "t = " << t;
    }
  }
  // Back to normal: from 10 frames after the fault on, the motion error (RMS)
  // is that of the same frames without the fault, to 25 % or 0.5 mm.
  const auto faulty = MotionErrors(run), clean = MotionErrors(baseline);
  double sf = 0, sc = 0;
  int n = 0;
  for (const auto& [tenths, mm] : faulty) {
    if (tenths < std::lround(10 * (to_s + 1.0)) || !clean.count(tenths)) continue;
    sf += mm * mm;
    sc += clean.at(tenths) * clean.at(tenths);
    ++n;
  }
  if (to_s < 100) {
    ASSERT_GT(n, 5);
    EXPECT_LE(std::sqrt(sf / n), 1.25 * std::sqrt(sc / n) + 0.5) << "motion RMS after the fault against the clean run";
  }
}

// Frames whose time lies in [from, to).
std::vector<const json*> During(const ClipRun& run, double from_s, double to_s) {
  std::vector<const json*> out;
  for (const json& r : run.results) {
    const double t = r["t_s"];
    if (t >= from_s - 1e-9 && t < to_s - 1e-9) out.push_back(&r);
  }
  return out;
}

TEST(Faults, BlackCameraIsReportedAndItsCornersUnavailable) {
  const ClipRun run = RunScenario("fault_black");
  ExpectSurvives(run, 1.5, 41);
  const auto during = During(run, 1.0, 1.5);
  ASSERT_EQ(during.size(), 5u);
  for (const json* r : during) {
    EXPECT_EQ((*r)["cameras"]["left"], "shows no image");
    EXPECT_EQ((*r)["bev"]["status"], "degraded");
    for (const char* c : {"front_left", "rear_left"}) {
      EXPECT_EQ((*r)["obstacles"][c]["status"], "unavailable") << c;
      EXPECT_EQ((*r)["obstacles"][c]["reason"], "left camera shows no image") << c;
    }
    EXPECT_EQ((*r)["obstacles"]["front_right"]["status"], "ok");
    // The ego-motion has the right side alone and says so (issue 6, bar 4).
    EXPECT_EQ((*r)["motion"]["status"], "degraded");
    EXPECT_NE((*r)["motion"]["reason"].get<std::string>().find("left ROI not seen"), std::string::npos);
  }
}

TEST(Faults, FrozenCameraIsReportedFromItsFirstRepeat) {
  const ClipRun run = RunScenario("fault_frozen");
  ExpectSurvives(run, 1.5, 41);
  const auto during = During(run, 1.0, 1.5);
  ASSERT_EQ(during.size(), 5u);
  EXPECT_EQ((*during[0])["cameras"]["front"], "ok");  // the image it then repeats is genuine
  for (size_t i = 1; i < during.size(); ++i) {
    EXPECT_EQ((*during[i])["cameras"]["front"], "frozen");
    EXPECT_EQ((*during[i])["bev"]["status"], "degraded");
    EXPECT_EQ((*during[i])["obstacles"]["front_left"]["reason"], "front camera frozen");
  }
}

TEST(Faults, DroppedFramesAreATimestampJumpTheMotionSpans) {
  const ClipRun run = RunScenario("fault_drop");
  ExpectSurvives(run, 1.3, 38);  // frames at 1.0, 1.1, 1.2 never arrive
  EXPECT_TRUE(During(run, 1.0, 1.3).empty());
  // The first frame after the gap: motion over 0.4 s (0.6 m), measured, not guessed.
  for (size_t i = 0; i < run.results.size(); ++i) {
    if (std::abs(run.results[i]["t_s"].get<double>() - 1.3) > 1e-6) continue;
    EXPECT_EQ(run.results[i]["motion"]["status"], "ok");
    EXPECT_NEAR(run.evaluation[i]["motion"]["truth_dx_m"].get<double>(), 0.6, 0.01);
    EXPECT_LT(run.evaluation[i]["motion"]["trans_error_mm"].get<double>(), 5.0);
  }
}

TEST(Faults, CalibrationErrorKeepsTheRunGoingAndTheBevFailsItsBars) {
  // The calibration check alone: the pipeline keeps the calibration it is given.
  const ClipRun run = RunScenario("fault_calibration", "--no-calibration-refinement");
  ExpectSurvives(run, 1e9, 41);
  // The front camera's 2 degrees shift its ground by centimetres at the seams:
  // the bench sees it in the tile shift (the BEV bar is 0.3 px).
  double worst = 0;
  for (const json& e : run.evaluation) worst = std::max(worst, e["bev_tile_shift_px"].get<double>());
  EXPECT_GT(worst, 0.3);
  // The pipeline sees it too: the front corners' ground stops lining up with
  // the side cameras' while the rear corners agree. Not at once (it needs three
  // of four measurements, one every 5 frames), but within the clip, and it
  // names the front camera only.
  int suspect = 0;
  for (const json& r : run.results) {
    const std::string reason = r["bev"]["reason"];
    if (reason.find("calibration suspect") == std::string::npos) continue;
    ++suspect;
    EXPECT_EQ(reason.rfind("front calibration suspect", 0), 0u) << reason;
    EXPECT_EQ(r["bev"]["status"], "degraded");
  }
  EXPECT_GT(suspect, 5);
  for (const json& r : Baseline().results) {
    EXPECT_EQ(r["bev"]["reason"].get<std::string>().find("calibration"), std::string::npos) << "clean run, t = " << r["t_s"];
  }
}

// The frames whose results say the refinement found a correction.
std::vector<int> RefinedFrames(const ClipRun& run) {
  std::vector<int> frames;
  for (size_t i = 0; i < run.results.size(); ++i) {
    if (run.results[i]["calibration"]["refined"].get<bool>()) frames.push_back(static_cast<int>(i));
  }
  return frames;
}

TEST(Faults, CalibrationYawIsRefinedOnline) {
  const ClipRun run = RunScenario("fault_calibration");
  ExpectSurvives(run, 1e9, 41);
  // The front camera's 2 degrees are measured in its two corners, while the
  // rear ones agree, and corrected once each corner has three clear
  // measurements (one every 5 frames; the cone passing the front-left corner
  // pulls two of its peaks under the refiner's 0.7: frame 25).
  const std::vector<int> refined = RefinedFrames(run);
  ASSERT_FALSE(refined.empty()) << "never refined";
  const int first = refined.front(), last = refined.back();
  EXPECT_LE(first, 30);
  ASSERT_LT(last + 5, static_cast<int>(run.results.size())) << "too late to see the new tables at work";
  const json& yaw = run.results.back()["calibration"]["yaw_correction_deg"];
  EXPECT_NEAR(yaw["front"].get<double>(), 2.0, 0.3) << yaw;
  for (const char* other : {"rear", "left", "right"}) EXPECT_NEAR(yaw[other].get<double>(), 0.0, 0.2) << yaw;
  // With the new tables (from the frame after the last correction on) the BEV
  // lines up with the truth again, within its bar (0.3 px; 2.6 px before),
  // and the check no longer names a camera.
  for (size_t i = static_cast<size_t>(last) + 1; i < run.results.size(); ++i) {
    EXPECT_LE(run.evaluation[i]["bev_tile_shift_px"].get<double>(), 0.3) << "t = " << run.results[i]["t_s"];
    EXPECT_EQ(run.results[i]["bev"]["reason"].get<std::string>().find("calibration"), std::string::npos)
        << "t = " << run.results[i]["t_s"];
  }
  // An exact calibration is left alone.
  for (const json& r : Baseline().results) {
    EXPECT_TRUE(r["calibration"]["refinement"].get<bool>());
    EXPECT_FALSE(r["calibration"]["refined"].get<bool>()) << "clean run, t = " << r["t_s"];
    for (const auto& [camera, deg] : r["calibration"]["yaw_correction_deg"].items()) EXPECT_EQ(deg.get<double>(), 0.0) << camera;
  }
}

// Two cameras off at once (front +1 degree, left -1), on flat markings: after
// the first correction the near-obstacle corners are right in every frame.
// nod_calibration_1deg (front +1 degree, left -1) with the pipeline's
// calibration given by `flags`: both corrected, the others untouched, and
// every corner right after the first correction.
void ExpectTwoCamerasRefined(const std::string& flags) {
  // (It misses the 0.995 over the whole clip: the frames before the correction.)
  const ClipRun run = RunScenario("nod_calibration_1deg", flags, "nod_stress", 1);
  ASSERT_EQ(run.results.size(), 51u);
  const std::vector<int> refined = RefinedFrames(run);
  ASSERT_FALSE(refined.empty()) << "never refined";
  const int first = refined.front();
  EXPECT_LE(first, 15);
  const json& yaw = run.results.back()["calibration"]["yaw_correction_deg"];
  EXPECT_NEAR(yaw["front"].get<double>(), 1.0, 0.15) << yaw;
  EXPECT_NEAR(yaw["left"].get<double>(), -1.0, 0.15) << yaw;
  EXPECT_EQ(yaw["rear"].get<double>(), 0.0) << yaw;
  EXPECT_EQ(yaw["right"].get<double>(), 0.0) << yaw;
  int wrong_before = 0;
  for (size_t i = 0; i < run.evaluation.size(); ++i) {
    for (const json& c : run.evaluation[i]["corners"]) {
      if (!c["available"].get<bool>() || c["present"] == c["truth_present"]) continue;
      if (static_cast<int>(i) <= first) {
        ++wrong_before;
      } else {
        ADD_FAILURE() << c["corner"] << " wrong at frame " << i << ", after the correction at " << first;
      }
    }
  }
  EXPECT_GT(wrong_before, 0);  // (the misregistration was real: the front-left corner sees it first)
}

TEST(Faults, TwoCamerasYawAreRefinedAndTheCornersAreRightAgain) { ExpectTwoCamerasRefined(""); }

// The same through a homography rig's calibration (each camera's lens and
// ground homography; the centres, and so the yaw correction about them, from
// the homographies' decomposition).
TEST(Faults, TwoCamerasYawAreRefinedOnAHomographyRig) { ExpectTwoCamerasRefined("--pipeline-ground-homography"); }

// Frames in which a camera's view is reported obstructed (dirt on the lens).
int ObstructedFrames(const ClipRun& run, const char* camera) {
  int n = 0;
  for (const json& r : run.results) {
    if (r["cameras"][camera].get<std::string>().find("obstructed") != std::string::npos) ++n;
  }
  return n;
}

TEST(Faults, LensBlobIsReportedWhileItLasts) {
  const ClipRun run = RunScenario("fault_lens_blob");
  ExpectSurvives(run, 5.5, 91, LongBaseline());
  // The dirt is on the right camera from 1.0 s to 5.5 s while the car drives
  // 1.5 m/s. The monitor speaks once the patch has stayed still over 6 m of
  // driving (so that a parked car's flat side, passing by, is not taken for
  // dirt), i.e. from about 5.1 s; it degrades the BEV with the camera's name,
  // and stops as soon as the dirt is gone.
  const auto during = During(run, 5.2, 5.5);
  ASSERT_EQ(during.size(), 3u);
  for (const json* r : during) {
    const std::string said = (*r)["cameras"]["right"];
    EXPECT_NE(said.find("view obstructed"), std::string::npos) << "t = " << (*r)["t_s"] << ": " << said;
    EXPECT_EQ((*r)["bev"]["status"], "degraded");
    EXPECT_NE((*r)["bev"]["reason"].get<std::string>().find("right view obstructed"), std::string::npos);
  }
  for (const json& r : run.results) {
    const double t = r["t_s"];
    if (t >= 1.0 - 1e-9 && t < 5.5 - 1e-9) continue;
    for (const char* camera : {"front", "rear", "left", "right"}) EXPECT_EQ(r["cameras"][camera], "ok") << camera << " t = " << t;
  }
  for (const char* camera : {"front", "rear", "left"}) EXPECT_EQ(ObstructedFrames(run, camera), 0) << camera;
  for (const char* camera : {"front", "rear", "left", "right"}) EXPECT_EQ(ObstructedFrames(LongBaseline(), camera), 0) << camera;
}

TEST(Faults, NoiseAndExposureJumpAreSurvivedAndNotTakenForDirt) {
  for (const char* name : {"fault_noise", "fault_exposure_jump"}) {
    SCOPED_TRACE(name);
    const ClipRun run = RunScenario(name);
    ExpectSurvives(run, 1.5, 41);
    for (const char* camera : {"front", "rear", "left", "right"}) EXPECT_EQ(ObstructedFrames(run, camera), 0) << camera;
  }
}

}  // namespace
