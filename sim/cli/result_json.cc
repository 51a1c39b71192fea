#include "sim/cli/result_json.h"

#include <cmath>

namespace avm::sim {

nlohmann::json CornersJson(const NearObstacleResult& o) {
  nlohmann::json out = nlohmann::json::object();
  for (Corner c : kAllCorners) {
    const CornerResult& r = o.corners[static_cast<int>(c)];
    out[CornerName(c)] = {{"status", StatusName(r.status)}, {"reason", r.reason}, {"present", r.present},
                          {"pixels", r.pixels}, {"occluding_pixels", r.occluding_pixels}, {"carried", r.carried},
                          {"threshold", r.threshold}, {"x_m", r.closest_m.x()},
                          {"y_m", r.closest_m.y()}, {"distance_m", r.distance_m},
                          {"view_ratio", r.view_ratio}};
    // NaN (no long edge) is written as null.
    out[CornerName(c)]["lateral_m"] = std::isfinite(r.lateral_m) ? nlohmann::json(r.lateral_m) : nlohmann::json(nullptr);
    out[CornerName(c)]["longitudinal_m"] =
        std::isfinite(r.longitudinal_m) ? nlohmann::json(r.longitudinal_m) : nlohmann::json(nullptr);
    if (r.agreement_measured) {
      out[CornerName(c)]["agreement"] = {{"dx_m", r.agreement_shift_m.x()}, {"dy_m", r.agreement_shift_m.y()},
                                         {"peak", r.agreement_peak}, {"texture", r.agreement_texture},
                                         {"off_fraction", r.off_fraction}};
    }
  }
  out["vignetting_at_90"] = o.vignetting_at_90;
  out["ms"] = o.ms;
  return out;
}

nlohmann::json AttitudeJson(const BodyAttitude& a) {
  return {{"roll_deg", a.roll_rad * 180 / M_PI}, {"pitch_deg", a.pitch_rad * 180 / M_PI}, {"height_mm", 1000 * a.height_m}};
}

nlohmann::json ResultJson(int frame, double t_s, const FrameResult& r) {
  nlohmann::json gains = nlohmann::json::array();
  for (const cv::Vec3d& g : r.bev.frame.gains) gains.push_back({g[0], g[1], g[2]});
  const EgoMotionResult& m = r.motion;
  nlohmann::json cameras = nlohmann::json::object();
  for (CameraId id : kAllCameras) {
    const CameraHealth& h = r.cameras[Index(id)];
    cameras[CameraName(id)] = !h.usable ? h.reason : h.warning.empty() ? std::string("ok") : h.warning;
  }
  nlohmann::json yaw = nlohmann::json::object();
  for (CameraId id : kAllCameras) yaw[CameraName(id)] = r.yaw_correction_rad[Index(id)] * 180 / M_PI;
  // Infinite (some direction not pinned by the inliers) is written as null.
  const nlohmann::json predicted =
      std::isfinite(m.predicted_error_mm) ? nlohmann::json(m.predicted_error_mm) : nlohmann::json(nullptr);
  // (The refit with the attitude terms: the body's change since the last
  // frame, used or not; zeros where it does not run.)
  const nlohmann::json attitude = AttitudeJson({m.attitude_change[0], m.attitude_change[1], m.attitude_change[2]});
  // The body's attitude (the attitude refinement): the tables' correction,
  // and this frame's measurement against them where one was made (null
  // otherwise; a corner without an answer null).
  nlohmann::json measured = nullptr;
  if (r.attitude.measured) {
    nlohmann::json heights = nlohmann::json::object();
    for (Corner c : kAllCorners) {
      const auto& h = r.attitude.height_m[static_cast<int>(c)];
      heights[CornerName(c)] = h ? nlohmann::json(1000 * *h) : nlohmann::json(nullptr);
    }
    measured = {{"corner_height_mm", heights},
                {"attitude", r.attitude.attitude ? AttitudeJson(*r.attitude.attitude) : nlohmann::json(nullptr)},
                {"residual_mm", 1000 * r.attitude.residual_m}};
  }
  return {{"frame", frame},
          {"t_s", t_s},
          {"cameras", cameras},
          {"calibration", {{"refinement", r.calibration_refinement}, {"yaw_correction_deg", yaw},
                           {"refined", r.calibration_refined}, {"ms", r.calibration_ms},
                           {"attitude_refinement", r.attitude_refinement},
                           {"attitude_correction", AttitudeJson(r.attitude_correction)}, {"attitude_measured", measured}}},
          {"bev", {{"status", StatusName(r.bev.status)}, {"reason", r.bev.reason}, {"ms", r.bev.ms}, {"gains_bgr", gains}}},
          {"motion", {{"status", StatusName(m.status)}, {"reason", m.reason}, {"dx_m", m.motion.dx_m},
                      {"dy_m", m.motion.dy_m}, {"dyaw_rad", m.motion.dyaw_rad}, {"tracked", m.tracked},
                      {"after_fb", m.after_fb}, {"after_filter", m.after_filter}, {"inliers", m.inliers}, {"predicted_error_mm", predicted}, {"attitude_change", attitude},
                      {"attitude_chi2", m.attitude_chi2}, {"rocking", m.rocking}, {"attitude_terms", m.attitude_terms}, {"ms", m.ms}}},
          {"underbody", {{"status", StatusName(r.underbody.status)}, {"reason", r.underbody.reason},
                         {"filled_fraction", r.underbody.filled_fraction}, {"sources", r.underbody.sources},
                         {"ms", r.underbody.ms}}},
          {"obstacles", CornersJson(r.obstacles)},
          {"pad", {{"status", StatusName(r.pad.status)}, {"reason", r.pad.reason}, {"x_m", r.pad.centre_m.x()},
                   {"y_m", r.pad.centre_m.y()}, {"yaw_deg", r.pad.yaw_rad * 180 / M_PI},
                   {"longitudinal_m", r.pad.longitudinal_m}, {"lateral_m", r.pad.lateral_m},
                   {"yaw_offset_deg", r.pad.yaw_offset_rad * 180 / M_PI}, {"aligned", r.pad.aligned},
                   {"parallax_x_mm", 1000 * r.pad.parallax_m.x()}, {"parallax_y_mm", 1000 * r.pad.parallax_m.y()},
                   {"guidance", r.pad.guidance}, {"ms", r.pad.ms}}}};
}

}  // namespace avm::sim
