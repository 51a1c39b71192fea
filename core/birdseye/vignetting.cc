#include "core/birdseye/vignetting.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/Dense>

namespace avm {
namespace {

constexpr double kQuarterTurn = 1.5707963267948966;

// The regressors of a pair: r_a^2 - r_b^2 and r_a^4 - r_b^4.
Eigen::Vector2d Regressors(const VignettingPair& p) {
  const double ra = p.off_axis_a / kQuarterTurn, rb = p.off_axis_b / kQuarterTurn;
  const double a2 = ra * ra, b2 = rb * rb;
  return {a2 - b2, a2 * a2 - b2 * b2};
}

}  // namespace

void VignettingEstimator::Options::Check() const {
  if (!(forget >= 0 && forget < 1)) throw std::invalid_argument("vignetting.forget must be in [0, 1)");
  if (!(ridge > 0)) throw std::invalid_argument("vignetting.ridge must be > 0");
  for (const double c : cut_offs) {
    if (!(c > 0)) throw std::invalid_argument("vignetting.cut_offs must each be > 0");
  }
  if (min_pairs < 1) throw std::invalid_argument("vignetting.min_pairs must be >= 1");
}

VignettingEstimator::VignettingEstimator(const Options& options) : options_(options) { options_.Check(); }

double Vignetting::LogFalloff(double off_axis_rad) const {
  const double r = off_axis_rad / kQuarterTurn, r2 = r * r;
  return a2 * r2 + a4 * r2 * r2;
}

double Vignetting::At90() const { return std::exp(a2 + a4); }

uint16_t OffAxisCode(double off_axis_rad) {
  return static_cast<uint16_t>(std::clamp(std::lround(off_axis_rad / kOffAxisUnitRad), 0L, 65535L));
}

std::vector<uint16_t> UndoFactors(const Vignetting& v, double widest_rad) {
  constexpr double step_rad = kOffAxisUnitRad * (1 << kUndoShift);
  std::vector<uint16_t> table(kUndoEntries);
  for (size_t i = 0; i < kUndoEntries; ++i) {
    const double angle = std::min((static_cast<double>(i) + 0.5) * step_rad, widest_rad);
    const double log_falloff = std::clamp(v.LogFalloff(angle), -std::log(4.0), std::log(256.0));
    table[i] = static_cast<uint16_t>(std::clamp(std::lround(256.0 * std::exp(-log_falloff)), 0L, 1023L));
  }
  return table;
}

bool VignettingEstimator::Update(const std::vector<std::vector<VignettingPair>>& groups) {
  Eigen::Vector2d model(estimate_.a2, estimate_.a4);
  offsets_.assign(groups.size(), 0.0);
  kept_.assign(groups.size(), 0);
  std::vector<double> centre(groups.size(), 0.0), sum_y(groups.size(), 0.0);
  std::vector<Eigen::Vector2d> sum_x(groups.size(), Eigen::Vector2d::Zero());
  // Each pair's regressors and log ratio, once.
  std::vector<std::vector<std::array<float, 3>>> rows(groups.size());
  for (size_t g = 0; g < groups.size(); ++g) {
    if (static_cast<int>(groups[g].size()) < options_.min_pairs) continue;
    rows[g].reserve(groups[g].size());
    for (const VignettingPair& p : groups[g]) {
      const Eigen::Vector2d x = Regressors(p);
      rows[g].push_back({static_cast<float>(x.x()), static_cast<float>(x.y()), p.log_ratio});
    }
  }
  Eigen::Matrix2d frame_normal = Eigen::Matrix2d::Zero();
  Eigen::Vector2d frame_rhs = Eigen::Vector2d::Zero();
  bool taught = false;
  std::vector<float> residuals;
  for (size_t round = 0; round < options_.cut_offs.size(); ++round) {
    const float cut = static_cast<float>(options_.cut_offs[round]);
    const float m2 = static_cast<float>(model.x()), m4 = static_cast<float>(model.y());
    frame_normal.setZero();
    frame_rhs.setZero();
    taught = false;
    for (size_t g = 0; g < groups.size(); ++g) {
      const std::vector<std::array<float, 3>>& r = rows[g];
      kept_[g] = 0;
      if (r.empty()) continue;
      if (round == 0) {
        // The first round starts from the median: obstacles may cover much of an overlap.
        residuals.resize(r.size());
        for (size_t i = 0; i < r.size(); ++i) residuals[i] = r[i][2] - m2 * r[i][0] - m4 * r[i][1];
        auto mid = residuals.begin() + static_cast<std::ptrdiff_t>(residuals.size() / 2);
        std::nth_element(residuals.begin(), mid, residuals.end());
        centre[g] = *mid;
      }
      const float c = static_cast<float>(centre[g]);
      double sw = 0, sy = 0, s1 = 0, s2 = 0, s11 = 0, s12 = 0, s22 = 0, s1y = 0, s2y = 0;
      for (const std::array<float, 3>& row : r) {
        const float x1 = row[0], x2 = row[1], y = row[2];
        if (!(std::abs(y - m2 * x1 - m4 * x2 - c) < cut)) continue;
        sw += 1;
        sy += y;
        s1 += x1;
        s2 += x2;
        s11 += x1 * x1;
        s12 += x1 * x2;
        s22 += x2 * x2;
        s1y += x1 * y;
        s2y += x2 * y;
      }
      if (sw < options_.min_pairs) continue;
      kept_[g] = static_cast<int>(sw);
      sum_y[g] = sy;
      sum_x[g] = Eigen::Vector2d(s1, s2);
      // The group's constant eliminated: the centred equations.
      frame_normal(0, 0) += s11 - s1 * s1 / sw;
      frame_normal(0, 1) += s12 - s1 * s2 / sw;
      frame_normal(1, 1) += s22 - s2 * s2 / sw;
      frame_rhs.x() += s1y - s1 * sy / sw;
      frame_rhs.y() += s2y - s2 * sy / sw;
      taught = true;
    }
    if (!taught) break;
    frame_normal(1, 0) = frame_normal(0, 1);
    const Eigen::Matrix2d a = options_.forget * normal_ + frame_normal + options_.ridge * Eigen::Matrix2d::Identity();
    const Eigen::Vector2d b = options_.forget * rhs_ + frame_rhs;
    const Eigen::Vector2d solved = a.ldlt().solve(b);
    if (solved.allFinite()) model = solved;
    // The next round cuts around each group's constant under the model just solved.
    for (size_t g = 0; g < groups.size(); ++g) {
      if (kept_[g] > 0) centre[g] = (sum_y[g] - sum_x[g].dot(model)) / kept_[g];
    }
  }
  // (A frame whose last round keeps too few pairs teaches nothing, whatever
  // the rounds before it kept.)
  if (!taught || !frame_normal.allFinite() || !frame_rhs.allFinite()) {
    offsets_.assign(groups.size(), 0.0);
    kept_.assign(groups.size(), 0);
    return false;
  }
  for (size_t g = 0; g < groups.size(); ++g) {
    offsets_[g] = kept_[g] > 0 ? (sum_y[g] - sum_x[g].dot(model)) / kept_[g] : 0.0;
  }
  normal_ = options_.forget * normal_ + frame_normal;
  rhs_ = options_.forget * rhs_ + frame_rhs;
  estimate_.a2 = model.x();
  estimate_.a4 = model.y();
  ++frames_;
  return true;
}

}  // namespace avm
