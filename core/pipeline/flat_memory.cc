#include "core/pipeline/flat_memory.h"

#include <Eigen/Geometry>

namespace avm {

std::vector<FlatMemory::Footprint> FlatMemory::Update(double t_s, std::vector<Footprint> found,
                                                      const std::optional<Motion2>& motion) {
  auto centre = [](const Footprint& f) -> Eigen::Vector2d { return 0.5 * (f[0] + f[2]); };
  std::vector<Entry> kept;
  for (const Footprint& f : found) kept.push_back({f, t_s});
  if (motion) {
    // A point p of the last frame is R(-dyaw) (p - t) in this one.
    const Eigen::Rotation2Dd back(-motion->dyaw_rad);
    const Eigen::Vector2d t(motion->dx_m, motion->dy_m);
    const size_t n_found = found.size();
    for (Entry old : entries_) {
      if (!(t_s - old.seen_t_s <= keep_s_) || old.footprint.size() < 3) continue;
      for (Eigen::Vector2d& p : old.footprint) p = back * (p - t);
      bool again = false;
      for (size_t k = 0; k < n_found; ++k) again = again || (centre(found[k]) - centre(old.footprint)).norm() < 0.2;
      if (again) continue;
      found.push_back(old.footprint);
      kept.push_back(std::move(old));
    }
  }
  entries_ = std::move(kept);
  return found;
}

}  // namespace avm
