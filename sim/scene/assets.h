#pragma once
// The project's generated object models: what `avmbench make-assets` writes to
// scenes/assets/*.gltf. All in the project frame (x forward, y left, z up), base
// on z = 0, low-poly and self-contained. Parts a scenario may recolour carry the
// material name "paint" (an object's `paint_rgb` key).

#include <functional>
#include <string>
#include <vector>

#include "sim/scene/mesh.h"

namespace avm::sim {

// A traffic cone: square base plate and an orange frustum with a white band;
// 0.75 m tall.
Model MakeConeModel(int segments = 32);

// A wireless-charging ground pad: a 0.6 x 0.5 x 0.045 m slab centred on the
// origin, long side along x. Seen from above: a light grey field of
// 0.54 x 0.44 m inside a 3 cm dark band (1.5 cm of dark blue border on the top,
// 1.5 cm of dark housing bevel), a coil ring around the centre and an arrow
// towards +x, so that its centre and its yaw (the arrow breaks the symmetry)
// are visible from above.
inline constexpr double kPadLengthM = 0.6, kPadWidthM = 0.5, kPadHeightM = 0.045;
Model MakeChargingPadModel();

// A low-poly car: body, glasshouse, four wheels, lights; origin at the centre of
// its footprint, front towards +x. The body colour is the "paint" material.
struct CarShape {
  double length_m = 4.5, width_m = 1.8, height_m = 1.45;
  double wheelbase_m = 2.7, rear_overhang_m = 0.9;
  std::array<double, 3> paint_rgb = {0.55, 0.07, 0.06};
};
Model MakeCarModel(const CarShape& shape = {});

// A kerb stone: 2 m along x, 0.15 m wide, 0.12 m high, chamfered top edge
// towards -y (the road side); centred on the origin.
Model MakeCurbModel();

// A speed bump: 2 m across (y), 0.5 m along x, 0.06 m high, a circular-segment
// profile with yellow and black stripes.
Model MakeSpeedBumpModel();

// A standing pedestrian, 1.75 m tall, facing +x; the shirt is "paint".
Model MakePedestrianModel();

// A 2.5 m fence panel along x: three posts, two rails and pickets, 1.1 m high.
Model MakeFenceModel();

// A bollard: a 0.2 m diameter yellow post, 0.9 m high, with a black band.
Model MakeBollardModel(int segments = 16);

// A manhole cover: a cast-iron textured disc of 0.32 m radius, 4 mm above the
// ground (a flat distractor, not an obstacle).
Model MakeManholeModel();

// A painted road arrow, 1.6 m long along +x, 3 mm above the ground.
Model MakeRoadArrowModel();

struct GeneratedAsset {
  std::string file;  // name inside the assets folder, e.g. "car.gltf"
  std::function<Model()> make;
};
// Every asset `avmbench make-assets` writes, in a fixed order.
const std::vector<GeneratedAsset>& GeneratedAssets();

}  // namespace avm::sim
