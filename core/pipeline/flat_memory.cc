#include "core/pipeline/flat_memory.h"

#include <Eigen/Geometry>

namespace avm {

std::vector<FlatMemory::Footprint> FlatMemory::Update(double t_s, const std::vector<Footprint>& found,
                                                      const std::optional<Motion2>& motion) {
  std::vector<Footprint> out;
  std::vector<Entry> kept;
  // Adds `f` unless a pad already out lies within 0.2 m of it.
  auto add = [&](const Footprint& f, double seen_t_s) {
    const Eigen::Vector2d c = 0.5 * (f[0] + f[2]);
    for (const Footprint& o : out) {
      if ((0.5 * (o[0] + o[2]) - c).norm() < 0.2) return;
    }
    out.push_back(f);
    kept.push_back({f, seen_t_s});
  };
  for (const Footprint& f : found) {
    if (f.size() >= 3) add(f, t_s);
  }
  if (motion) {
    for (Entry old : entries_) {
      if (!(t_s - old.seen_t_s <= keep_s_)) continue;
      for (Eigen::Vector2d& p : old.footprint) p = IntoCurrentFrame(*motion, p);
      add(old.footprint, old.seen_t_s);
    }
  }
  entries_ = std::move(kept);
  return out;
}

}  // namespace avm
