#include "core/birdseye/bev_geometry.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace avm {
namespace {

int Pixels(double extent_m, double m_per_px) {
  return static_cast<int>(std::lround(extent_m / m_per_px));
}

}  // namespace

void BevGeometry::Check() const {
  if (!(m_per_px > 0) || !std::isfinite(m_per_px)) {
    throw std::invalid_argument("bev m_per_px must be > 0, got " + std::to_string(m_per_px));
  }
  if (!(x_max_m > x_min_m) || !(y_max_m > y_min_m)) {
    throw std::invalid_argument("bev extent is empty: x [" + std::to_string(x_min_m) + ", " +
                                std::to_string(x_max_m) + "], y [" + std::to_string(y_min_m) + ", " +
                                std::to_string(y_max_m) + "]");
  }
  for (double extent : {x_max_m - x_min_m, y_max_m - y_min_m}) {
    if (std::abs(Pixels(extent, m_per_px) * m_per_px - extent) > 1e-6 * extent) {
      throw std::invalid_argument("bev extent " + std::to_string(extent) +
                                  " m is not a whole number of pixels at " + std::to_string(m_per_px) +
                                  " m/px");
    }
  }
  if (width_px() > 20000 || height_px() > 20000) {
    throw std::invalid_argument("bev is larger than 20000 px on a side");
  }
}

Eigen::Matrix3d BevGeometry::VehicleFromPixelMatrix() const {
  const Eigen::Vector2d o = VehicleFromPixel({0, 0});
  Eigen::Matrix3d m = Eigen::Matrix3d::Identity();
  m.block<2, 1>(0, 0) = VehicleFromPixel({1, 0}) - o;
  m.block<2, 1>(0, 1) = VehicleFromPixel({0, 1}) - o;
  m.block<2, 1>(0, 2) = o;
  return m;
}

int BevGeometry::width_px() const { return Pixels(y_max_m - y_min_m, m_per_px); }
int BevGeometry::height_px() const { return Pixels(x_max_m - x_min_m, m_per_px); }

Eigen::Vector2d BevGeometry::VehicleFromPixel(const Eigen::Vector2d& pixel) const {
  return {x_max_m - (pixel.y() + 0.5) * m_per_px, y_max_m - (pixel.x() + 0.5) * m_per_px};
}

Eigen::Vector2d BevGeometry::PixelFromVehicle(const Eigen::Vector2d& p) const {
  return {(y_max_m - p.y()) / m_per_px - 0.5, (x_max_m - p.x()) / m_per_px - 0.5};
}

BevGeometry BevGeometry::Centred(double cx, double cy, double extent_m, double m_per_px) {
  BevGeometry g;
  g.x_min_m = cx - 0.5 * extent_m;
  g.x_max_m = cx + 0.5 * extent_m;
  g.y_min_m = cy - 0.5 * extent_m;
  g.y_max_m = cy + 0.5 * extent_m;
  g.m_per_px = m_per_px;
  return g;
}

}  // namespace avm
