// `avmbench run`: render a scenario, feed the frames to the core pipeline, compare
// every output with truth, and say pass or fail.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <limits>
#include <optional>
#include <regex>
#include <set>
#include <tuple>
#include <utility>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/pipeline/pipeline.h"
#include "sim/cli/commands.h"
#include "sim/cli/progress.h"
#include "sim/cli/result_json.h"
#include "sim/eval/overlay.h"
#include "sim/eval/report.h"
#include "sim/eval/scenario_metrics.h"
#include "sim/render/camera_effects.h"
#include "sim/render/faults.h"
#include "sim/render/renderer.h"
#include "sim/scene/assets.h"
#include "sim/scene/world.h"
#include "sim/truth/frame_truth.h"

namespace avm::sim {
namespace {

namespace fs = std::filesystem;

struct RunArgs {
  std::vector<std::string> scenarios;
  std::string out;
  std::string shard;
  std::string pipeline_rig;
  bool pipeline_ground_only = false;
  bool pipeline_ground_homography = false;
  int frames = -1;
  double resolution_scale = 0;  // > 0: overrides the scenario's render.resolution_scale
  std::string motion_filter = "motion-field";
  bool motion_end_rois = false;
  bool motion_no_slip_prior = false;
  bool motion_attitude = false;
  bool no_motion_attitude = false;
  bool save_bev = false;
  bool save_overlay = false;
  bool feature_truth = false;
  bool bev_point_sampling = false;
  bool bev_keep_vignetting = false;
  bool no_calibration_refinement = false;
  std::string underbody_state;  // restore before the first frame (if the file exists), save after the last
};

struct Verdict {
  std::string scenario;
  std::map<std::string, double> values;
  std::map<std::string, Threshold> thresholds;
  bool pass = true;
};

// "K/N" -> the scenarios whose index i (0-based, in the order given) has i % N == K - 1.
std::vector<std::string> Shard(const std::vector<std::string>& all, const std::string& spec) {
  if (spec.empty()) return all;
  std::smatch m;
  if (!std::regex_match(spec, m, std::regex(R"((\d+)/(\d+))"))) throw std::invalid_argument("--shard " + spec + ": expected K/N");
  const int k = std::stoi(m[1]), n = std::stoi(m[2]);
  if (n < 1 || k < 1 || k > n) throw std::invalid_argument("--shard " + spec + ": need 1 <= K <= N");
  std::vector<std::string> out;
  for (size_t i = 0; i < all.size(); ++i) {
    if (static_cast<int>(i % static_cast<size_t>(n)) == k - 1) out.push_back(all[i]);
  }
  return out;
}

// The pad overlay of the report: estimate (green), truth (magenta), coil (yellow
// cross); returns the caption.
std::string DrawPad(cv::Mat& image, const BevGeometry& bev, const PadResult& pad, const Eigen::Vector2d& truth_centre,
                    double truth_yaw, const Eigen::Vector2d& coil) {
  DrawPadOutline(image, bev, truth_centre, truth_yaw, cv::Scalar(255, 0, 255));
  if (pad.status != StageStatus::kUnavailable) DrawPadOutline(image, bev, pad.centre_m, pad.yaw_rad, cv::Scalar(0, 255, 0));
  const Eigen::Vector2d c = bev.PixelFromVehicle(coil);
  cv::drawMarker(image, cv::Point(cvRound(c.x()), cvRound(c.y())), cv::Scalar(0, 255, 255), cv::MARKER_CROSS, 12, 1);
  char text[200];
  if (pad.status == StageStatus::kUnavailable) {
    std::snprintf(text, sizeof(text), "pad: %s (truth magenta, coil yellow)", pad.reason.c_str());
  } else {
    std::snprintf(text, sizeof(text), "pad (green; truth magenta; coil yellow): %s, error %.1f mm, %.2f deg",
                  pad.guidance.c_str(), 1000 * (pad.centre_m - truth_centre).norm(),
                  std::abs(WrapAngle(pad.yaw_rad - truth_yaw)) * 180 / M_PI);
  }
  return text;
}

void WriteAtomically(const fs::path& path, const std::string& text) {
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream out(tmp);
    if (!out) throw std::runtime_error(tmp.string() + ": cannot write");
    out << text;
    if (!out) throw std::runtime_error(tmp.string() + ": write failed");
  }
  fs::rename(tmp, path);
}

// For --feature-truth: per BEV pixel, how far [px] it lies from the edge of
// the ego car's own shadow (the ground's top views with and without it,
// `unshadowed` empty when it casts none, differ inside the shadow) and from a
// surface over 5 cm (`heights`, NaN: none); infinitely far where there is none.
std::pair<cv::Mat, cv::Mat> FeatureTruthDistances(const cv::Mat& ground, const cv::Mat& unshadowed, const cv::Mat& heights) {
  auto distance_to = [](const cv::Mat& mask) {
    cv::Mat px;
    if (cv::countNonZero(mask) == 0) {
      px = cv::Mat(mask.size(), CV_32F, cv::Scalar(std::numeric_limits<float>::infinity()));
    } else {
      cv::distanceTransform(~mask, px, cv::DIST_L2, cv::DIST_MASK_PRECISE);
    }
    return px;
  };
  cv::Mat edge(heights.size(), CV_8U, cv::Scalar(0));
  if (!unshadowed.empty()) {
    cv::Mat diff, grey, inside, grown;
    cv::absdiff(ground, unshadowed, diff);
    cv::cvtColor(diff, grey, cv::COLOR_BGR2GRAY);
    inside = grey > 8;
    cv::dilate(inside, grown, cv::Mat());
    cv::erode(inside, inside, cv::Mat());
    edge = grown & ~inside;
  }
  return {distance_to(edge), distance_to(heights > 0.05f)};
}

Verdict RunScenario(const std::string& file, const RunArgs& args) {
  Scenario scenario = LoadScenario(file);
  if (args.resolution_scale > 0) scenario.SetResolutionScale(args.resolution_scale);
  Verdict verdict;
  verdict.scenario = scenario.name;
  verdict.thresholds = ParseExpect(scenario.expect, file);  // before any work: a bad key fails fast
  const fs::path dir = fs::path(args.out) / scenario.name;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw std::runtime_error(dir.string() + ": cannot create output folder (" + ec.message() + ")");
  fs::remove(dir / "metrics.json", ec);  // never leave an old verdict beside new frames
  fs::remove(dir / "features.csv", ec);  // nor an earlier run's optional outputs
  fs::remove_all(dir / "overlay", ec);
  {
    std::ofstream probe(dir / ".write_test");
    if (!probe) throw std::runtime_error(dir.string() + ": output folder is not writable");
  }
  fs::remove(dir / ".write_test");

  const World world = BuildWorld(scenario);
  auto context = CreateOsMesaContext();
  Renderer renderer(*context, world, scenario.rig, scenario.lighting, RendererOptions::From(scenario.render));
  const CameraEffects effects(scenario.rig, scenario.camera_effects, scenario.seed);
  // The pipeline sees only the images, timestamps and a calibration: the
  // scenario's rig, or another one (a mis-calibrated rig, say) when asked.
  Rig pipeline_rig = scenario.rig;
  if (!args.pipeline_rig.empty()) pipeline_rig = LoadRig(args.pipeline_rig);
  FaultInjector faults(scenario.faults, scenario.seed);
  pipeline_rig = faults.PipelineRig(pipeline_rig);
  // As a calibration of the ground alone, or a homography rig's, would see the cameras, when asked.
  const BevRig bev_rig = args.pipeline_ground_only         ? GroundOnly(MakeBevRig(pipeline_rig))
                         : args.pipeline_ground_homography ? FromGroundHomographies(pipeline_rig)
                                                           : MakeBevRig(pipeline_rig);
  // 1 cm/px at full resolution; coarser with the cameras at CI size, so the BEV
  // asks no more of the images than they hold.
  BevGeometry bev = DefaultBev(scenario.rig);
  bev.m_per_px = 0.01 / std::min(1.0, scenario.render.resolution_scale);
  PipelineOptions pipeline_options;
  if (args.motion_filter == "histogram") pipeline_options.motion.filter = ObstacleFilter::kHistogram;
  else if (args.motion_filter != "motion-field") throw std::invalid_argument("--motion-filter " + args.motion_filter + ": expected histogram or motion-field");
  if (args.motion_end_rois) pipeline_options.motion.end_max_corners = 50;
  if (args.motion_no_slip_prior) pipeline_options.motion.slip_sigma_mm = 0;
  if (args.motion_attitude) pipeline_options.motion.attitude_terms = AttitudeTerms::kOn;
  if (args.no_motion_attitude) pipeline_options.motion.attitude_terms = AttitudeTerms::kOff;
  if (args.bev_point_sampling) pipeline_options.stitch.mip_levels = 1;
  if (args.bev_keep_vignetting) pipeline_options.stitch.undo_vignetting = false;
  if (args.no_calibration_refinement) pipeline_options.refine_calibration = false;
  Pipeline pipeline(bev_rig, bev, pipeline_options);
  // In kMotionField mode, what the filter removes is what RANSAC rejects.
  const bool histogram = pipeline_options.motion.filter == ObstacleFilter::kHistogram;
  const BevRig truth_body = MakeBevRig(scenario.rig);
  // The evaluator's own lookups from the true rig (the pipeline's may be wrong on purpose).
  const BevStitcher truth_stitcher(truth_body, bev, pipeline_options.stitch);
  const SurfaceHeightTruth height_truth(scenario.rig, truth_stitcher);
  // The pad the evaluator checks: the first object of class charging_pad; the
  // truth verdict uses the scenario rig's coil and the pipeline's tolerances.
  int pad_object = -1;
  for (size_t i = 0; i < world.objects.size() && pad_object < 0; ++i) {
    if (world.objects[i].class_name == "charging_pad") pad_object = static_cast<int>(i);
  }
  const Eigen::Vector2d car_centre(0.5 * (truth_body.body_x_min_m + truth_body.body_x_max_m), 0.0);
  const PadAligner truth_aligner(bev, scenario.rig.vehicle.receiver_coil_in_vehicle.head<2>(), car_centre,
                                 pipeline_options.pad);

  SaveRig(scenario.rig, (dir / "rig.yaml").string());
  std::ofstream truth_file(dir / "truth.jsonl"), tum_file(dir / "trajectory_truth.tum"), results_file(dir / "results.jsonl"),
      eval_file(dir / "evaluation.jsonl"), estimate_file(dir / "trajectory_estimate.tum");
  if (!truth_file || !tum_file || !results_file || !eval_file || !estimate_file) throw std::runtime_error(dir.string() + ": cannot write outputs");
  tum_file << "# world_from_vehicle of " << scenario.name << ": t tx ty tz qx qy qz qw\n";
  estimate_file << "# integrated ego-motion of " << scenario.name
                << ", placed at the first truth pose (evaluation only): t tx ty tz qx qy qz qw\n";
  Eigen::Isometry3d previous_truth = Eigen::Isometry3d::Identity(), first_truth = Eigen::Isometry3d::Identity();
  bool delivered_before = false;  // a frame has reached the pipeline (the first may be dropped)
  double travelled_m = 0;
  Eigen::Isometry3d estimate = Eigen::Isometry3d::Identity();  // the last frame's, placed at the first truth pose
  if (args.save_bev) fs::create_directories(dir / "bev");
  if (args.save_overlay) fs::create_directories(dir / "overlay");
  std::ofstream feature_file;
  if (args.feature_truth) {
    feature_file.open(dir / "features.csv");
    if (!feature_file) throw std::runtime_error((dir / "features.csv").string() + ": cannot write");
    feature_file << "frame,x_px,y_px,truth_height_m,removed,rotating,ego_shadow_edge_px,obstacle_px\n"
                 << std::setprecision(9);  // (a height just over 5 cm reads as such)
  }
  cv::VideoWriter video((dir / "bev.mp4").string(), cv::VideoWriter::fourcc('m', 'p', '4', 'v'), scenario.frame_rate_hz,
                        bev.size());
  if (!video.isOpened()) throw std::runtime_error((dir / "bev.mp4").string() + ": cannot open video writer");

  if (!args.underbody_state.empty() && fs::exists(args.underbody_state)) pipeline.RestoreUnderbody(args.underbody_state);
  std::optional<FrameResult> last_result;
  const int count = args.frames >= 0 ? std::min(args.frames, scenario.FrameCount()) : scenario.FrameCount();
  ScenarioMetrics metrics;
  ReportInput report;
  report.scenario = scenario.name;
  report.description = scenario.description;
  const std::set<int> snapshot_frames = {0, count / 2, count - 1};
  // The under-car truth lit as the view saw its ground (the ego car's shadow then).
  const bool ego_shadow = scenario.lighting.shadows && world.ego_body;
  const cv::Rect under_car = cv::boundingRect(pipeline.stitcher().body_mask());
  ObservedLighting lighting(bev, under_car, pipeline_options.underbody.margin_m + 0.1);
  // The ground some camera had seen: the most the under-vehicle view can show.
  std::vector<Eigen::Isometry3d> poses;
  for (int f = 0; f < count; ++f) poses.push_back(scenario.WorldFromVehicleAt(scenario.FrameTime(f)));
  SeenGround seen_ground(bev, under_car, pipeline_options.underbody.margin_m, poses);
  ProgressBar bar("run " + scenario.name, count);
  for (int f = 0; f < count; ++f) {
    const double t = scenario.FrameTime(f);
    const Eigen::Isometry3d world_from_vehicle = scenario.WorldFromVehicleAt(t);
    if (faults.Dropped(t)) {  // nothing delivered: the pipeline sees a timestamp jump
      bar.Update(f + 1);
      continue;
    }
    FrameInput input;
    input.t_s = t;
    const auto cams = RenderSensorFrame(renderer, effects, scenario, f);
    // Faults change the images in place; only then does the pipeline get copies.
    for (int c = 0; c < 4; ++c) input.images[c] = scenario.faults.empty() ? cams[c].bgr : cams[c].bgr.clone();
    faults.Apply(f, t, input.images);
    const FrameResult result = pipeline.Process(input);
    // Truth side: the evaluator is the only code that sees both.
    const TopView ground = renderer.RenderTopView(bev, world_from_vehicle, t, false);
    const TopView objects = renderer.RenderTopView(bev, world_from_vehicle, t, true);
    std::array<cv::Mat, 4> ids;
    for (int c = 0; c < 4; ++c) ids[c] = cams[c].instance_id;
    const BevFrameMetrics m = EvaluateBev(result.bev.frame, ground, objects, ids, pipeline.stitcher(), truth_body);
    metrics.AddFrame(m, result.bev.status == StageStatus::kOk, result.bev.ms);
    // Relative-motion truth: the current vehicle pose in the previous vehicle frame.
    nlohmann::json motion_eval = nullptr;
    if (!delivered_before) {
      first_truth = world_from_vehicle;
      delivered_before = true;
    } else {
      const Pose6 truth_step = ToPose6(previous_truth.inverse() * world_from_vehicle);
      travelled_m += std::hypot(truth_step.x_m, truth_step.y_m);
      const bool answered = result.motion.status != StageStatus::kUnavailable;
      const double te = std::hypot(result.motion.motion.dx_m - truth_step.x_m, result.motion.motion.dy_m - truth_step.y_m);
      const double ye = std::abs(WrapAngle(result.motion.motion.dyaw_rad - truth_step.yaw_rad));
      metrics.AddMotion(answered, result.motion.status == StageStatus::kOk, te, ye, result.motion.ms,
                        result.motion.attitude_terms);
      motion_eval = {{"answered", answered}, {"trans_error_mm", 1000 * te}, {"yaw_error_deg", ye * 180 / M_PI},
                     {"truth_dx_m", truth_step.x_m}, {"truth_dy_m", truth_step.y_m}, {"truth_dyaw_rad", truth_step.yaw_rad}};
    }
    previous_truth = world_from_vehicle;
    // The under-vehicle view against the ground as it looks without the car on
    // it, lit as it was when the view saw it.
    TopView under_truth = ground;
    cv::Mat unshadowed_bgr;  // the ground without the ego car's shadow (when it casts one)
    if (ego_shadow) {
      const TopView unshadowed = renderer.RenderTopView(bev, world_from_vehicle, t, false, /*ego_shadow=*/false);
      unshadowed_bgr = unshadowed.bgr;
      lighting.Add(t, world_from_vehicle, ground.bgr, unshadowed.bgr);
      under_truth.bgr = lighting.LitTruth(t, world_from_vehicle, unshadowed.bgr, result.underbody.observed, result.underbody.age_s);
    }
    UnderbodyFrameMetrics um =
        EvaluateUnderbody(result.underbody.composite, result.underbody.region, result.underbody.observed, under_truth, objects,
                          static_cast<int>(std::lround(0.1 / bev.m_per_px)));
    um.seen_fraction = seen_ground.SeenFraction(world_from_vehicle);
    seen_ground.Add(world_from_vehicle, result.bev.frame.unknown);
    metrics.AddUnderbody(um, travelled_m, scenario.rig.vehicle.length_m, bev.m_per_px, result.underbody.ms);
    // The pad against its truth pose, while it is within the search.
    nlohmann::json pad_eval = nullptr;
    Eigen::Vector2d pad_truth_centre = Eigen::Vector2d::Zero();
    double pad_truth_yaw = 0;
    if (pad_object >= 0) {
      const Eigen::Isometry3d vehicle_from_pad =
          PlanarPart(world_from_vehicle).inverse() * world.objects[pad_object].WorldFromObjectAt(t);
      PadResult truth_pad;
      truth_pad.centre_m = vehicle_from_pad.translation().head<2>();
      truth_pad.yaw_rad = ToPose6(vehicle_from_pad).yaw_rad;
      pad_truth_centre = truth_pad.centre_m;
      pad_truth_yaw = truth_pad.yaw_rad;
      if ((truth_pad.centre_m - car_centre).cwiseAbs().maxCoeff() < pipeline_options.pad.search_half_m - 0.4) {
        truth_aligner.Offsets(truth_pad);
        const bool found = result.pad.status != StageStatus::kUnavailable;
        const double ce = (result.pad.centre_m - truth_pad.centre_m).norm();
        const double ye = std::abs(WrapAngle(result.pad.yaw_rad - truth_pad.yaw_rad));
        metrics.AddPad(found, ce, ye, result.pad.aligned == truth_pad.aligned, result.pad.ms);
        pad_eval = {{"found", found}, {"centre_error_mm", 1000 * ce}, {"yaw_error_deg", ye * 180 / M_PI},
                    {"truth_aligned", truth_pad.aligned}, {"truth_longitudinal_m", truth_pad.longitudinal_m},
                    {"truth_lateral_m", truth_pad.lateral_m}};
      }
    }
    // Near obstacles per corner against the objects taller than 5 cm.
    const NearObstacleDetector& detector = pipeline.obstacle_detector();
    const std::array<CornerTruth, 4> corner_truth =
        EvaluateCornerTruth(world, t, world_from_vehicle, bev, detector, truth_body);
    nlohmann::json corner_eval = nlohmann::json::array();
    metrics.AddObstacleTime(result.obstacles.ms);
    for (Corner c : kAllCorners) {
      const CornerResult& cr = result.obstacles.corners[static_cast<int>(c)];
      const CornerTruth& truth = corner_truth[static_cast<int>(c)];
      const bool available = cr.status != StageStatus::kUnavailable;
      double ratio = -1, error = 0, point_error = 0;
      if (available && cr.present && truth.present) {
        point_error = error = (cr.closest_m - truth.closest_m).norm();
        // A long object is located by its near edge's distance from the side
        // (or the bumper): the detector's own figure for it, else its closest
        // point's offset.
        if (truth.shape == TruthShape::kAlongSide) {
          const double said = std::isfinite(cr.lateral_m) ? cr.lateral_m : LateralOffset(truth_body, c, cr.closest_m);
          error = std::abs(said - truth.edge_m);
        } else if (truth.shape == TruthShape::kAcross) {
          const double said =
              std::isfinite(cr.longitudinal_m) ? cr.longitudinal_m : LongitudinalOffset(truth_body, c, cr.closest_m);
          error = std::abs(said - truth.edge_m);
        }
        ratio = error / std::max(0.01 * truth.distance_m, 0.03);
      }
      // A true positive whose long edge is of the other kind than the object's.
      const bool wrong_edge = available && cr.present && truth.present &&
                              ((truth.shape == TruthShape::kAlongSide && std::isfinite(cr.longitudinal_m)) ||
                               (truth.shape == TruthShape::kAcross && std::isfinite(cr.lateral_m)));
      metrics.AddCorner(available, cr.present, truth.present, ratio, error, point_error, wrong_edge);
      if (detector.region(c).empty()) continue;
      static constexpr const char* kShapeNames[] = {"compact", "along_side", "across"};
      corner_eval.push_back({{"corner", CornerName(c)}, {"available", available}, {"present", cr.present},
                             {"truth_present", truth.present}, {"truth_distance_m", truth.distance_m},
                             {"truth_x_m", truth.closest_m.x()}, {"truth_y_m", truth.closest_m.y()},
                             {"truth_shape", kShapeNames[static_cast<int>(truth.shape)]}, {"truth_edge_m", truth.edge_m},
                             {"error_m", error}, {"point_error_m", point_error},
                             {"wrong_edge", wrong_edge}});
    }
    // Per-feature truth for the obstacle filter: the height of the surface
    // under each feature, translation and rotation apart.
    if (!result.motion.features.empty() && motion_eval.is_object()) {
      std::array<cv::Mat, 4> distances;
      for (int c = 0; c < 4; ++c) distances[c] = cams[c].distance_m;
      const cv::Mat heights = height_truth.Heights(distances);
      const bool rotating = std::abs(motion_eval["truth_dyaw_rad"].get<double>()) >= 0.5 * M_PI / 180;
      cv::Mat shadow_px, obstacle_px;
      if (args.feature_truth) std::tie(shadow_px, obstacle_px) = FeatureTruthDistances(ground.bgr, unshadowed_bgr, heights);
      const float window_half = static_cast<float>(pipeline_options.motion.klt_window_px / 2);
      for (const TrackedFeature& feature : result.motion.features) {
        const cv::Point p(cvRound(feature.current_px.x), cvRound(feature.current_px.y));
        if (p.x < 0 || p.y < 0 || p.x >= heights.cols || p.y >= heights.rows) continue;
        const float h = heights.at<float>(p);
        if (!std::isfinite(h)) continue;
        const bool removed = histogram ? feature.removed_by_filter : !feature.inlier;
        metrics.AddFilterOutcome(h > 0.05f, removed, rotating);
        if (!args.feature_truth) continue;
        const float to_shadow = shadow_px.at<float>(p), to_obstacle = obstacle_px.at<float>(p);
        if (h <= 0.05f) {
          metrics.AddGroundFeature(to_shadow <= window_half    ? ScenarioMetrics::GroundFeature::kEgoShadowEdge
                                   : to_obstacle <= window_half ? ScenarioMetrics::GroundFeature::kBesideObstacle
                                                                : ScenarioMetrics::GroundFeature::kOpen,
                                   removed);
        }
        feature_file << f << "," << feature.current_px.x << "," << feature.current_px.y << "," << h << "," << removed << ","
                     << rotating << "," << to_shadow << "," << to_obstacle << "\n";
      }
    }
    // The body's attitude against the ground (its load and bounce) and the
    // one the pipeline's tables carry the cameras by.
    const Pose6 body = ToPose6(PlanarPart(world_from_vehicle).inverse() * world_from_vehicle);
    const BodyAttitude truth_attitude{body.roll_rad, body.pitch_rad, body.z_m};
    const BodyAttitude& tables = result.attitude_correction;
    if (result.attitude_refinement) {
      metrics.SetAttitudeError(std::max(std::abs(tables.pitch_rad - truth_attitude.pitch_rad),
                                        std::abs(tables.roll_rad - truth_attitude.roll_rad)),
                               std::abs(tables.height_m - truth_attitude.height_m));
    }
    estimate = first_truth * result.odometry_from_vehicle;
    estimate_file << TumLine(t, estimate) << "\n";
    eval_file << nlohmann::json{{"frame", f}, {"t_s", t}, {"bev_psnr_db", m.psnr_db}, {"bev_tile_shift_px", m.worst_tile_shift_px},
                                {"bev_tiles", m.tiles}, {"bev_seen_fraction", m.seen_fraction}, {"motion", motion_eval},
                                {"underbody", {{"filled_fraction", um.filled_fraction}, {"seen_fraction", um.seen_fraction}, {"psnr_db", um.psnr_db}, {"shift_px", um.shift_px},
                                               {"shift_forward_mm", -1000 * bev.m_per_px * um.shift.y},
                                               {"shift_left_mm", -1000 * bev.m_per_px * um.shift.x},
                                               {"travelled_m", travelled_m}}},
                                {"pad", pad_eval}, {"corners", corner_eval}, {"faults", faults.ActiveAt(t)},
                                {"attitude", {{"truth", AttitudeJson(truth_attitude)}, {"tables", AttitudeJson(tables)}}},
                                {"pose_error_m", (estimate.translation() - world_from_vehicle.translation()).head<2>().norm()}}
                     .dump()
              << "\n";
    report.t_s.push_back(t);
    results_file << ResultJson(f, t, result).dump() << "\n";
    if (!args.underbody_state.empty()) last_result = result;
    truth_file << ToJson(MakeFrameTruth(scenario, world, f)).dump() << "\n";
    tum_file << TumLine(t, world_from_vehicle) << "\n";
    video.write(result.underbody.composite);
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.png", f);
    if (args.save_bev) cv::imwrite((dir / "bev" / name).string(), result.underbody.composite);
    if (snapshot_frames.count(f) || args.save_overlay) {
      ReportSnapshot snap{t, result.underbody.composite.clone(), objects.bgr.clone(), ""};
      // Near obstacles (sim/eval/overlay.h), and truth's closest points magenta.
      DrawObstacles(snap.bev, bev, detector, result.obstacles, truth_body);
      for (Corner c : kAllCorners) {
        const CornerTruth& truth = corner_truth[static_cast<int>(c)];
        if (detector.region(c).empty() || !truth.present) continue;
        const Eigen::Vector2d p = bev.PixelFromVehicle(truth.closest_m);
        cv::circle(snap.bev, cv::Point(cvRound(p.x()), cvRound(p.y())), 3, cv::Scalar(255, 0, 255), 2);
      }
      if (pad_eval.is_object()) snap.caption = DrawPad(snap.bev, bev, result.pad, pad_truth_centre, pad_truth_yaw,
                                                       scenario.rig.vehicle.receiver_coil_in_vehicle.head<2>());
      if (args.save_overlay) cv::imwrite((dir / "overlay" / name).string(), snap.bev);
      if (snapshot_frames.count(f)) report.snapshots.push_back(std::move(snap));
    }
    bar.Update(f + 1);
  }
  video.release();
  if (last_result) pipeline.SaveUnderbody(args.underbody_state, *last_result);
  metrics.SetDrift((estimate.translation() - previous_truth.translation()).head<2>().norm(), travelled_m);
  verdict.values = metrics.Values();
  report.frames = metrics.frames();
  report.values = verdict.values;
  report.thresholds = verdict.thresholds;
  report.series["bev_psnr_db"] = metrics.psnr();
  report.series["bev_tile_shift_px"] = metrics.shift();
  WriteReport(report, dir.string());

  nlohmann::json mj = {{"scenario", scenario.name}, {"file", file}, {"frames", metrics.frames()}};
  for (const auto& [name, value] : verdict.values) {
    nlohmann::json entry = {{"value", value}};
    const auto t = verdict.thresholds.find(name);
    if (t != verdict.thresholds.end()) {
      if (t->second.min) entry["min"] = *t->second.min;
      if (t->second.max) entry["max"] = *t->second.max;
      entry["verdict"] = t->second.Holds(value) ? "pass" : "fail";
      verdict.pass = verdict.pass && t->second.Holds(value);
    }
    mj["metrics"][name] = entry;
  }
  for (const auto& [name, t] : verdict.thresholds) {
    if (!verdict.values.count(name)) {
      mj["metrics"][name] = {{"verdict", "fail"}, {"why", "no value"}};
      verdict.pass = false;
    }
  }
  auto stage_ms = [&](const char* key) { return verdict.values.count(key) ? verdict.values.at(key) : 0.0; };
  mj["stage_ms"] = {{"bev", stage_ms("bev_ms")}, {"motion", stage_ms("motion_ms")}, {"underbody", stage_ms("underbody_ms")},
                    {"pad", stage_ms("pad_ms")}, {"obstacles", stage_ms("nod_ms")}};
  mj["verdict"] = verdict.pass ? "pass" : "fail";
  WriteAtomically(dir / "metrics.json", mj.dump(2) + "\n");  // last: only a finished run has a verdict
  return verdict;
}

void PrintTable(const std::vector<Verdict>& verdicts) {
  std::printf("%-28s %-20s %12s %14s  %s\n", "scenario", "metric", "value", "threshold", "verdict");
  for (const Verdict& v : verdicts) {
    for (const auto& [name, value] : v.values) {
      const auto t = v.thresholds.find(name);
      const bool has = t != v.thresholds.end();
      std::printf("%-28s %-20s %12.4g %14s  %s\n", v.scenario.c_str(), name.c_str(), value,
                  has ? t->second.Describe().c_str() : "-", has ? (t->second.Holds(value) ? "pass" : "FAIL") : "");
    }
  }
  // Near-obstacle detection pooled over the scenarios (issue 8 counts all frames of a set together).
  double frames = 0, wrong = 0, negatives = 0, false_positives = 0, wrong_edges = 0;
  for (const Verdict& v : verdicts) {
    auto get = [&](const char* name) { const auto it = v.values.find(name); return it == v.values.end() ? 0.0 : it->second; };
    frames += get("nod_corner_frames");
    wrong += get("nod_wrong_frames");
    negatives += get("nod_negative_frames");
    false_positives += get("nod_false_positive_frames");
    wrong_edges += get("nod_wrong_edge_frames");
  }
  if (verdicts.size() > 1 && frames > 0) {
    std::printf("near obstacles, all scenarios: accuracy %.4f over %.0f corner-frames, false positives %.4f of %.0f negatives, "
                "%.0f long edges of the wrong kind\n",
                1 - wrong / frames, frames, negatives > 0 ? false_positives / negatives : 0.0, negatives, wrong_edges);
  }
  int pass = 0;
  for (const Verdict& v : verdicts) pass += v.pass;
  std::printf("%d of %zu scenarios pass\n", pass, verdicts.size());
}

int RunAll(const RunArgs& args) {
  std::vector<Verdict> verdicts;
  const std::vector<std::string> files = Shard(args.scenarios, args.shard);
  if (files.size() == 1) verdicts.push_back(RunScenario(files[0], args));  // an error is the run's error
  // A sweep goes on past a scenario that stops with an error, says which, and
  // exits 2 at the end.
  int errors = 0;
  for (size_t i = 0; files.size() > 1 && i < files.size(); ++i) {
    try {
      verdicts.push_back(RunScenario(files[i], args));
    } catch (const std::exception& e) {
      std::fprintf(stderr, "avmbench: error: %s: %s\n", files[i].c_str(), e.what());
      ++errors;
    }
  }
  PrintTable(verdicts);
  if (errors > 0) {
    throw std::runtime_error(std::to_string(errors) + " of " + std::to_string(files.size()) +
                             " scenarios stopped with an error (named above)");
  }
  for (const Verdict& v : verdicts) std::printf("report: %s/%s/report.html\n", args.out.c_str(), v.scenario.c_str());
  for (const Verdict& v : verdicts) {
    if (!v.pass) return 1;
  }
  return 0;
}

int Merge(const std::vector<std::string>& dirs) {
  std::vector<Verdict> verdicts;
  for (const std::string& d : dirs) {
    std::vector<fs::path> files;
    if (fs::exists(fs::path(d) / "metrics.json")) {
      files.push_back(fs::path(d) / "metrics.json");
    } else if (fs::is_directory(d)) {
      for (const auto& e : fs::directory_iterator(d)) {
        if (fs::exists(e.path() / "metrics.json")) files.push_back(e.path() / "metrics.json");
      }
    }
    if (files.empty()) throw std::runtime_error(d + ": no metrics.json here or one level down");
    std::sort(files.begin(), files.end());
    for (const fs::path& f : files) {
      const nlohmann::json j = JsonReader::ParseFile(f.string());
      Verdict v;
      v.scenario = j.value("scenario", f.parent_path().filename().string());
      for (const auto& [name, m] : j.at("metrics").items()) {
        if (m.contains("value")) v.values[name] = m["value"].get<double>();
        Threshold t;
        if (m.contains("min")) t.min = m["min"].get<double>();
        if (m.contains("max")) t.max = m["max"].get<double>();
        if (t.min || t.max) v.thresholds[name] = t;
      }
      v.pass = j.value("verdict", "fail") == "pass";
      verdicts.push_back(v);
    }
  }
  PrintTable(verdicts);
  for (const Verdict& v : verdicts) {
    if (!v.pass) return 1;
  }
  return 0;
}

}  // namespace

void RegisterRunCommand(CLI::App& app) {
  auto args = std::make_shared<RunArgs>();
  auto* cmd = app.add_subcommand("run", "Closed loop: render, run the core pipeline, compare with truth, pass or fail");
  cmd->add_option("scenarios", args->scenarios, "Scenario JSON files")->required();
  cmd->add_option("--out", args->out, "Output folder (one sub-folder per scenario)")->required();
  cmd->add_flag("--save-bev", args->save_bev, "Also write every BEV frame as PNG");
  cmd->add_flag("--save-overlay", args->save_overlay,
                "Also write every frame's report overlay as PNG (OUT/SCENARIO/overlay/: near-obstacle regions, detections and truth, the pad)");
  cmd->add_flag("--feature-truth", args->feature_truth,
                "Also write features.csv (every tracked ego-motion feature: its truth height, the filter's verdict, how far "
                "it lies from the ego car's shadow edge and from an obstacle's surface [BEV px]) and count the removed ground "
                "features by where they lie in metrics.json");
  cmd->add_option("--shard", args->shard, "Run only shard K of N (K/N, by position in the list)");
  cmd->add_option("--frames", args->frames, "Only the first N frames")->check(CLI::NonNegativeNumber);
  cmd->add_option("--resolution-scale", args->resolution_scale, "Override the scenarios' camera resolution scale (CI size: 0.5)")
      ->check(CLI::Range(0.05, 4.0));
  cmd->add_option("--motion-filter", args->motion_filter, "Ego-motion obstacle filter: motion-field or histogram (the paper's)")
      ->capture_default_str();
  cmd->add_flag("--motion-end-rois", args->motion_end_rois,
               "Ego-motion: also track boxes ahead of and behind the car while a side box is covered");
  cmd->add_flag("--motion-no-slip-prior", args->motion_no_slip_prior,
               "Ego-motion: without the prior that the rear axle does not slide sideways (the paper's similarity alone)");
  cmd->add_flag("--motion-attitude", args->motion_attitude,
               "Ego-motion: solve for the body's change of pitch, roll and height in every frame (priors 0.5 degrees and "
               "1 cm a frame), not only while the body is found rocking on its springs (the default)")
      ->excludes(cmd->add_flag("--no-motion-attitude", args->no_motion_attitude,
                               "Ego-motion: the planar motion alone in every frame, rocking or not (the paper's)"));
  cmd->add_flag("--bev-point-sampling", args->bev_point_sampling,
               "BEV: one bilinear sample of the full camera image per pixel (no mip levels; aliases the near ground)");
  cmd->add_flag("--bev-keep-vignetting", args->bev_keep_vignetting,
               "BEV: keep the lenses' vignetting (the near-obstacle detector's estimate is not undone in the stitch)");
  cmd->add_flag("--no-calibration-refinement", args->no_calibration_refinement,
               "Keep the calibration as given: no online refinement of the cameras' yaw, nor of the body's attitude, from the overlaps");
  cmd->add_option("--pipeline-rig", args->pipeline_rig, "Calibration the pipeline uses instead of the scenario's rig");
  cmd->add_flag("--pipeline-ground-only", args->pipeline_ground_only,
                "The pipeline's calibration knows the ground alone: no height layers, no camera centres");
  auto* homography = cmd->add_flag(
      "--pipeline-ground-homography", args->pipeline_ground_homography,
      "The pipeline's calibration is each camera's lens and ground homography, as the open surround-view project's "
      "files hold; the cameras' centres (the height layers, the pad's parallax, the yaw refinement) come from the "
      "homographies' decomposition");
  homography->excludes("--pipeline-ground-only");
  cmd->add_option("--underbody-state", args->underbody_state,
                  "Under-vehicle view across runs (an ignition cycle): restore it from this file before the first frame "
                  "if the file exists and the car has not moved, save it there after the last frame");
  cmd->callback([args] {
    const int rc = RunAll(*args);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
  auto dirs = std::make_shared<std::vector<std::string>>();
  auto* merge = app.add_subcommand("merge", "Join the metrics of several run folders (shards) into one table");
  merge->add_option("dirs", *dirs, "Run output folders")->required();
  merge->callback([dirs] {
    const int rc = Merge(*dirs);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace avm::sim
