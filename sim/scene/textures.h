#pragma once
// Procedural, seeded textures (RGBA8, R-G-B-A channel order, tileable where noted).

#include <cstdint>

#include <opencv2/core/mat.hpp>

namespace avm::sim {

// Asphalt: aggregate stones over a dark binder with low-frequency wear, seamless
// when repeated. `size_px` square; scale is set by the caller's tile size.
cv::Mat MakeAsphaltTexture(uint32_t seed, int size_px, double m_per_px);

// Brick pavers, 20 x 10 cm in running bond with 8 mm mortar joints; seamless when
// the tile is a multiple of 0.4 m.
cv::Mat MakeBrickTexture(uint32_t seed, int size_px, double m_per_px);

// Cement: light, fine-grained, with expansion joints every 2 m; seamless for
// tiles that are multiples of 2 m.
cv::Mat MakeCementTexture(uint32_t seed, int size_px, double m_per_px);

// Cracked concrete: weathered slabs with branching cracks 1-4 mm wide; seamless.
cv::Mat MakeConcreteTexture(uint32_t seed, int size_px, double m_per_px);

// A parking lot: asphalt with 10 cm white bay lines every 2.5 m across and a
// bay end line every 5 m; seamless for tiles that are multiples of 5 m.
cv::Mat MakeParkingLotTexture(uint32_t seed, int size_px, double m_per_px);

// Near-featureless epoxy floor: smooth colour, almost no texture.
cv::Mat MakeEpoxyTexture(uint32_t seed, int size_px, double m_per_px);

// A chessboard of cols x rows squares of square_px texels with a white border of
// border_px; corners fall exactly on texel boundaries.
cv::Mat MakeCheckerboardTexture(int cols, int rows, int square_px, int border_px);

// A flat colour (0..1 per channel), 4x4 texels.
cv::Mat MakeFlatTexture(double r, double g, double b);

}  // namespace avm::sim
