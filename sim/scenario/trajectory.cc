#include "sim/scenario/trajectory.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace avm::sim {
namespace {

bool Moves(const TrajectorySegment& s) { return s.kind != TrajectorySegment::Kind::kStop; }

double SegmentLength(const TrajectorySegment& s) {
  return s.kind == TrajectorySegment::Kind::kArc ? s.radius_m * std::abs(s.turn_rad) : s.length_m;
}

}  // namespace

void TrajectoryOptions::Check() const {
  if (!(accel_mps2 > 0) || !std::isfinite(accel_mps2)) {
    throw std::invalid_argument("trajectory accel_mps2 must be > 0, got " + std::to_string(accel_mps2));
  }
}

Trajectory::Trajectory(TrajectoryOptions options, std::vector<TrajectorySegment> segments)
    : options_(options) {
  options_.Check();
  const double a = options_.accel_mps2;
  PlanarPose pose = options_.start;
  double t = 0;
  double v_prev = 0;  // speed at the end of the previous piece
  for (size_t i = 0; i < segments.size(); ++i) {
    const TrajectorySegment& s = segments[i];
    const std::string where = "trajectory segment " + std::to_string(i) + ": ";
    Piece p;
    p.segment = s;
    p.start = pose;
    p.t0 = t;
    if (!Moves(s)) {
      if (!(s.duration_s > 0)) throw std::invalid_argument(where + "stop duration_s must be > 0");
      if (v_prev > 0) throw std::invalid_argument(where + "internal: stop entered while moving");
      t += s.duration_s;
    } else {
      if (!(s.speed_mps > 0)) throw std::invalid_argument(where + "speed_mps must be > 0");
      if (s.kind == TrajectorySegment::Kind::kArc) {
        if (!(s.radius_m > 0)) throw std::invalid_argument(where + "radius_m must be > 0");
        if (s.turn_rad == 0) throw std::invalid_argument(where + "turn_deg must not be 0");
      } else if (!(s.length_m > 0)) {
        throw std::invalid_argument(where + "length_m must be > 0");
      }
      p.length = SegmentLength(s);
      // Yaw change = curvature * signed travel, so reversing flips the sign.
      p.curvature = s.kind == TrajectorySegment::Kind::kArc
                        ? std::copysign(1.0 / s.radius_m, s.turn_rad) * (s.reverse ? -1.0 : 1.0)
                        : 0.0;
      // Exit speed: carry on into a following segment in the same direction,
      // stop before a stop, a change of direction or the end.
      const bool carry = i + 1 < segments.size() && Moves(segments[i + 1]) &&
                         segments[i + 1].reverse == s.reverse;
      p.v_in = v_prev;
      p.v_out = carry ? std::min(s.speed_mps, segments[i + 1].speed_mps) : 0.0;
      p.v_out = std::min(p.v_out, std::sqrt(p.v_in * p.v_in + 2 * a * p.length));
      if (p.v_in * p.v_in - p.v_out * p.v_out > 2 * a * p.length + 1e-9) {
        throw std::invalid_argument(where + "too short (" + std::to_string(p.length) +
                                    " m) to brake from " + std::to_string(p.v_in) + " m/s at " +
                                    std::to_string(a) + " m/s^2");
      }
      const double v_peak_sq = (2 * a * p.length + p.v_in * p.v_in + p.v_out * p.v_out) / 2;
      p.v_peak = std::min(s.speed_mps, std::sqrt(v_peak_sq));
      p.v_peak = std::max({p.v_peak, p.v_in, p.v_out});
      p.t_acc = (p.v_peak - p.v_in) / a;
      p.t_dec = (p.v_peak - p.v_out) / a;
      const double d_acc = (p.v_peak * p.v_peak - p.v_in * p.v_in) / (2 * a);
      const double d_dec = (p.v_peak * p.v_peak - p.v_out * p.v_out) / (2 * a);
      const double d_cruise = std::max(0.0, p.length - d_acc - d_dec);
      p.t_cruise = d_cruise / p.v_peak;
      t += p.t_acc + p.t_cruise + p.t_dec;
      v_prev = p.v_out;
      pose = Advance(pose, s.reverse ? -p.length : p.length, p.curvature);
    }
    p.t1 = t;
    pieces_.push_back(p);
  }
  duration_s_ = t;
}

void Trajectory::Travel(const Piece& p, double tau, double* distance, double* speed) {
  const double a_acc = p.t_acc > 0 ? (p.v_peak - p.v_in) / p.t_acc : 0.0;
  const double a_dec = p.t_dec > 0 ? (p.v_peak - p.v_out) / p.t_dec : 0.0;
  if (tau <= p.t_acc) {
    *speed = p.v_in + a_acc * tau;
    *distance = p.v_in * tau + 0.5 * a_acc * tau * tau;
    return;
  }
  const double d_acc = p.v_in * p.t_acc + 0.5 * a_acc * p.t_acc * p.t_acc;
  tau -= p.t_acc;
  if (tau <= p.t_cruise) {
    *speed = p.v_peak;
    *distance = d_acc + p.v_peak * tau;
    return;
  }
  tau = std::min(tau - p.t_cruise, p.t_dec);
  *speed = p.v_peak - a_dec * tau;
  *distance = std::min(p.length, d_acc + p.v_peak * p.t_cruise + p.v_peak * tau - 0.5 * a_dec * tau * tau);
}

PlanarPose Trajectory::Advance(const PlanarPose& start, double sd, double k) {
  PlanarPose out;
  out.yaw_rad = start.yaw_rad + k * sd;
  if (std::abs(k) < 1e-12) {
    out.x_m = start.x_m + sd * std::cos(start.yaw_rad);
    out.y_m = start.y_m + sd * std::sin(start.yaw_rad);
  } else {
    out.x_m = start.x_m + (std::sin(out.yaw_rad) - std::sin(start.yaw_rad)) / k;
    out.y_m = start.y_m - (std::cos(out.yaw_rad) - std::cos(start.yaw_rad)) / k;
  }
  return out;
}

const Trajectory::Piece& Trajectory::PieceAt(double t) const {
  for (const Piece& p : pieces_) {
    if (t < p.t1) return p;
  }
  return pieces_.back();
}

PlanarPose Trajectory::PoseAt(double t) const {
  if (pieces_.empty()) return options_.start;
  t = std::clamp(t, 0.0, duration_s_);
  const Piece& p = PieceAt(t);
  if (!Moves(p.segment)) return p.start;
  double distance = 0, speed = 0;
  Travel(p, t - p.t0, &distance, &speed);
  return Advance(p.start, p.segment.reverse ? -distance : distance, p.curvature);
}

double Trajectory::VelocityAt(double t) const {
  if (pieces_.empty() || t < 0 || t > duration_s_) return 0.0;
  const Piece& p = PieceAt(t);
  if (!Moves(p.segment)) return 0.0;
  double distance = 0, speed = 0;
  Travel(p, t - p.t0, &distance, &speed);
  return p.segment.reverse ? -speed : speed;
}

double Trajectory::YawRateAt(double t) const {
  if (pieces_.empty()) return 0.0;
  return VelocityAt(t) * PieceAt(std::clamp(t, 0.0, duration_s_)).curvature;
}

}  // namespace avm::sim
