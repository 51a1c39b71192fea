#pragma once
// Built-in models: the ground, simple solids and the calibration target.

#include <array>

#include <opencv2/core/mat.hpp>

#include "sim/scene/mesh.h"

namespace avm::sim {

// A square ground plane at z = 0 centred on (centre_x, centre_y), texture
// repeated every tile_m metres along world x and y.
Model MakeGroundModel(const cv::Mat& texture_rgba, double tile_m, double half_size_m,
                      double centre_x_m, double centre_y_m);

// A box with its base centred on the origin (z from 0 to size_z).
Model MakeBoxModel(const std::array<double, 3>& size_m, const std::array<double, 3>& rgb);

// A UV sphere centred on the origin.
Model MakeSphereModel(double radius_m, const std::array<double, 3>& rgb, bool unlit, int segments = 24);

// A flat disc in the local z = 0 plane, facing +z.
Model MakeDiscModel(double radius_m, const std::array<double, 3>& rgb, int segments = 48);

// A calibration chessboard of cols x rows squares of square_m, with a white border
// one square wide, in the local z = 0 plane facing +z and centred on the origin.
// Inner corner (i, j) (i along x, j along y, counted from the -x, -y corner) is at
// ((i + 1 - cols / 2) * square_m, (j + 1 - rows / 2) * square_m, 0).
Model MakeCheckerboardModel(int cols, int rows, double square_m);

}  // namespace avm::sim
