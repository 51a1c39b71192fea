#include "sim/scene/primitives.h"

#include <cmath>

#include "sim/scene/textures.h"

namespace avm::sim {
namespace {

using V3 = Eigen::Vector3f;
using V2 = Eigen::Vector2f;

Material Colour(const std::array<double, 3>& rgb, bool unlit = false) {
  Material m;
  m.base_color[0] = static_cast<float>(rgb[0]);
  m.base_color[1] = static_cast<float>(rgb[1]);
  m.base_color[2] = static_cast<float>(rgb[2]);
  m.unlit = unlit;
  return m;
}

void AddQuad(Primitive& prim, const V3& a, const V3& b, const V3& c, const V3& d, const V2& ta,
             const V2& tb, const V2& tc, const V2& td) {
  AddTriangle(prim, a, b, c, ta, tb, tc);
  AddTriangle(prim, a, c, d, ta, tc, td);
}

}  // namespace

Model MakeGroundModel(const cv::Mat& texture_rgba, double tile_m, double half_size_m, double cx,
                      double cy) {
  Model model;
  model.name = "ground";
  model.textures.push_back({texture_rgba, true});
  Material m;
  m.texture = 0;
  model.materials.push_back(m);
  Primitive prim;
  const float x0 = static_cast<float>(cx - half_size_m), x1 = static_cast<float>(cx + half_size_m);
  const float y0 = static_cast<float>(cy - half_size_m), y1 = static_cast<float>(cy + half_size_m);
  auto uv = [&](float x, float y) { return V2(static_cast<float>(x / tile_m), static_cast<float>(y / tile_m)); };
  // Split into a grid so that texture coordinates stay small relative to float precision.
  constexpr int kCells = 16;
  for (int i = 0; i < kCells; ++i) {
    for (int j = 0; j < kCells; ++j) {
      const float xa = x0 + (x1 - x0) * i / kCells, xb = x0 + (x1 - x0) * (i + 1) / kCells;
      const float ya = y0 + (y1 - y0) * j / kCells, yb = y0 + (y1 - y0) * (j + 1) / kCells;
      AddQuad(prim, V3(xa, ya, 0), V3(xb, ya, 0), V3(xb, yb, 0), V3(xa, yb, 0), uv(xa, ya), uv(xb, ya),
              uv(xb, yb), uv(xa, yb));
    }
  }
  model.primitives.push_back(std::move(prim));
  return model;
}

Model MakeBoxModel(const std::array<double, 3>& size, const std::array<double, 3>& rgb) {
  Model model;
  model.name = "box";
  model.materials.push_back(Colour(rgb));
  Primitive prim;
  const float hx = static_cast<float>(size[0] / 2), hy = static_cast<float>(size[1] / 2);
  const float h = static_cast<float>(size[2]);
  const V3 p[8] = {{-hx, -hy, 0}, {hx, -hy, 0}, {hx, hy, 0}, {-hx, hy, 0},
                   {-hx, -hy, h}, {hx, -hy, h}, {hx, hy, h}, {-hx, hy, h}};
  const V2 t0(0, 0), t1(1, 0), t2(1, 1), t3(0, 1);
  AddQuad(prim, p[4], p[5], p[6], p[7], t0, t1, t2, t3);  // top
  AddQuad(prim, p[0], p[3], p[2], p[1], t0, t1, t2, t3);  // bottom
  AddQuad(prim, p[0], p[1], p[5], p[4], t0, t1, t2, t3);  // -y
  AddQuad(prim, p[1], p[2], p[6], p[5], t0, t1, t2, t3);  // +x
  AddQuad(prim, p[2], p[3], p[7], p[6], t0, t1, t2, t3);  // +y
  AddQuad(prim, p[3], p[0], p[4], p[7], t0, t1, t2, t3);  // -x
  model.primitives.push_back(std::move(prim));
  return model;
}

Model MakeSphereModel(double radius, const std::array<double, 3>& rgb, bool unlit, int segments) {
  Model model;
  model.name = "sphere";
  model.materials.push_back(Colour(rgb, unlit));
  Primitive prim;
  const int rings = segments / 2;
  auto point = [&](int ring, int seg) {
    const double phi = M_PI * ring / rings;  // from +z down
    const double lam = 2 * M_PI * seg / segments;
    return V3(static_cast<float>(std::sin(phi) * std::cos(lam)), static_cast<float>(std::sin(phi) * std::sin(lam)),
              static_cast<float>(std::cos(phi)));
  };
  const float r = static_cast<float>(radius);
  for (int i = 0; i < rings; ++i) {
    for (int j = 0; j < segments; ++j) {
      const V3 a = point(i, j), b = point(i + 1, j), c = point(i + 1, j + 1), d = point(i, j + 1);
      const V2 t(0, 0);
      if (i > 0) AddTriangle(prim, {a * r, b * r, d * r}, {a, b, d}, {t, t, t});
      if (i < rings - 1) AddTriangle(prim, {b * r, c * r, d * r}, {b, c, d}, {t, t, t});
    }
  }
  model.primitives.push_back(std::move(prim));
  return model;
}

Model MakeDiscModel(double radius, const std::array<double, 3>& rgb, int segments) {
  Model model;
  model.name = "disc";
  model.materials.push_back(Colour(rgb));
  Primitive prim;
  const float r = static_cast<float>(radius);
  for (int j = 0; j < segments; ++j) {
    const double a0 = 2 * M_PI * j / segments, a1 = 2 * M_PI * (j + 1) / segments;
    AddTriangle(prim, V3(0, 0, 0), V3(r * std::cos(a0), r * std::sin(a0), 0),
                V3(r * std::cos(a1), r * std::sin(a1), 0), V2(0, 0), V2(0, 0), V2(0, 0));
  }
  model.primitives.push_back(std::move(prim));
  return model;
}

Model MakeCheckerboardModel(int cols, int rows, double square_m) {
  constexpr int kSquarePx = 32;
  Model model;
  model.name = "checkerboard";
  model.textures.push_back({MakeCheckerboardTexture(cols, rows, kSquarePx, kSquarePx), false});
  Material m;
  m.texture = 0;
  model.materials.push_back(m);
  Primitive prim;
  const float hx = static_cast<float>((cols + 2) * square_m / 2);
  const float hy = static_cast<float>((rows + 2) * square_m / 2);
  // Texture row 0 is the top of the image; put it at -y so that texel (u, v)
  // maps to (x, y) = (-hx + u * 2hx, -hy + v * 2hy).
  AddQuad(prim, V3(-hx, -hy, 0), V3(hx, -hy, 0), V3(hx, hy, 0), V3(-hx, hy, 0), V2(0, 0), V2(1, 0),
          V2(1, 1), V2(0, 1));
  model.primitives.push_back(std::move(prim));
  return model;
}

}  // namespace avm::sim
