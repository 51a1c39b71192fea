#include "sim/scene/assets.h"

#include <cmath>

#include <opencv2/imgproc.hpp>

#include "sim/scene/primitives.h"

namespace avm::sim {
namespace {

using V3 = Eigen::Vector3f;
using V2 = Eigen::Vector2f;
constexpr float kPi = static_cast<float>(M_PI);

Material Named(const std::string& name, double r, double g, double b) {
  Material m;
  m.name = name;
  m.base_color[0] = static_cast<float>(r);
  m.base_color[1] = static_cast<float>(g);
  m.base_color[2] = static_cast<float>(b);
  return m;
}

// Builds a model primitive by primitive, one per material.
class Builder {
 public:
  explicit Builder(std::string name) { model_.name = std::move(name); }
  // Starts drawing with a new material; returns its index.
  int Use(const Material& m) {
    model_.materials.push_back(m);
    model_.primitives.emplace_back();
    model_.primitives.back().material = static_cast<int>(model_.materials.size()) - 1;
    return model_.primitives.back().material;
  }
  Primitive& prim() { return model_.primitives.back(); }
  Model& model() { return model_; }

  void Quad(const V3& a, const V3& b, const V3& c, const V3& d, const V2& ta = V2(0, 0), const V2& tb = V2(1, 0),
            const V2& tc = V2(1, 1), const V2& td = V2(0, 1)) {
    AddTriangle(prim(), a, b, c, ta, tb, tc);
    AddTriangle(prim(), a, c, d, ta, tc, td);
  }
  // An axis-aligned box between corners lo and hi.
  void Box(const V3& lo, const V3& hi) {
    const V3 p[8] = {{lo.x(), lo.y(), lo.z()}, {hi.x(), lo.y(), lo.z()}, {hi.x(), hi.y(), lo.z()},
                     {lo.x(), hi.y(), lo.z()}, {lo.x(), lo.y(), hi.z()}, {hi.x(), lo.y(), hi.z()},
                     {hi.x(), hi.y(), hi.z()}, {lo.x(), hi.y(), hi.z()}};
    Quad(p[4], p[5], p[6], p[7]);
    Quad(p[0], p[3], p[2], p[1]);
    Quad(p[0], p[1], p[5], p[4]);
    Quad(p[1], p[2], p[6], p[5]);
    Quad(p[2], p[3], p[7], p[6]);
    Quad(p[3], p[0], p[4], p[7]);
  }
  // A prism: a star-shaped polygon in the plane of axes (a, b) extruded along
  // the third axis from w0 to w1. `axis` is the extrusion axis (0 = x, 1 = y).
  void Prism(const std::vector<V2>& polygon, int axis, float w0, float w1) {
    auto at = [&](const V2& q, float w) {
      return axis == 0 ? V3(w, q.x(), q.y()) : V3(q.x(), w, q.y());
    };
    V2 centre = V2::Zero();
    for (const V2& q : polygon) centre += q;
    centre /= static_cast<float>(polygon.size());
    const size_t n = polygon.size();
    for (size_t i = 0; i < n; ++i) {
      const V2& a = polygon[i];
      const V2& b = polygon[(i + 1) % n];
      Quad(at(a, w0), at(b, w0), at(b, w1), at(a, w1));
      AddTriangle(prim(), at(centre, w0), at(a, w0), at(b, w0), V2(0, 0), V2(0, 0), V2(0, 0));
      AddTriangle(prim(), at(centre, w1), at(b, w1), at(a, w1), V2(0, 0), V2(0, 0), V2(0, 0));
    }
  }
  // A capped cylinder with smooth sides between centres c0 and c1 (along x, y or z).
  void Cylinder(const V3& c0, const V3& c1, float radius, int segments) {
    const V3 axis = (c1 - c0).normalized();
    const V3 helper = std::abs(axis.z()) < 0.9f ? V3(0, 0, 1) : V3(1, 0, 0);
    const V3 u = axis.cross(helper).normalized(), v = axis.cross(u);
    const V2 t(0, 0);
    for (int j = 0; j < segments; ++j) {
      const float a0 = 2 * kPi * j / segments, a1 = 2 * kPi * (j + 1) / segments;
      const V3 n0 = std::cos(a0) * u + std::sin(a0) * v, n1 = std::cos(a1) * u + std::sin(a1) * v;
      AddTriangle(prim(), {c0 + radius * n0, c0 + radius * n1, c1 + radius * n1}, {n0, n1, n1}, {t, t, t});
      AddTriangle(prim(), {c0 + radius * n0, c1 + radius * n1, c1 + radius * n0}, {n0, n1, n0}, {t, t, t});
      AddTriangle(prim(), c0, c0 + radius * n1, c0 + radius * n0, t, t, t);
      AddTriangle(prim(), c1, c1 + radius * n0, c1 + radius * n1, t, t, t);
    }
  }
  void Sphere(const V3& centre, float radius, int segments) {
    const Model s = MakeSphereModel(radius, {1, 1, 1}, false, segments);
    for (Vertex v : s.primitives[0].vertices) {
      for (int k = 0; k < 3; ++k) v.position[k] += centre[k];
      prim().vertices.push_back(v);
    }
  }

 private:
  Model model_;
};

cv::Scalar Rgba(double r, double g, double b) { return cv::Scalar(r * 255, g * 255, b * 255, 255); }

// The pad's top: 2 mm per texel, column along +x, row along +y.
cv::Mat MakePadTopTexture() {
  constexpr double kMPerPx = 0.002;
  const int w = static_cast<int>(std::lround(kPadLengthM / kMPerPx));
  const int h = static_cast<int>(std::lround(kPadWidthM / kMPerPx));
  const cv::Scalar light = Rgba(0.82, 0.84, 0.86), blue = Rgba(0.08, 0.18, 0.48);
  cv::Mat t(h, w, CV_8UC4, light);
  const int border = 15;  // 3 cm of the texture (half of it under the housing's bevel)
  cv::rectangle(t, cv::Rect(0, 0, w, h), blue, 2 * border);
  constexpr int kShift = 4;  // sub-pixel drawing
  auto px = [&](double x_m, double y_m) {  // pad frame metres -> texel (fixed point)
    return cv::Point(static_cast<int>(std::lround((x_m / kMPerPx + (w - 1) / 2.0) * (1 << kShift))),
                     static_cast<int>(std::lround((y_m / kMPerPx + (h - 1) / 2.0) * (1 << kShift))));
  };
  cv::circle(t, px(0, 0), static_cast<int>(0.135 / kMPerPx * (1 << kShift)), blue, 15, cv::LINE_AA, kShift);
  cv::circle(t, px(0, 0), static_cast<int>(0.012 / kMPerPx * (1 << kShift)), blue, cv::FILLED, cv::LINE_AA, kShift);
  // Arrow towards +x between the ring and the front border.
  const std::vector<cv::Point> arrow = {px(0.175, -0.06), px(0.245, 0.0), px(0.175, 0.06)};
  cv::fillPoly(t, std::vector<std::vector<cv::Point>>{arrow}, blue, cv::LINE_AA, kShift);
  return t;
}

// Cast iron: dark grey with concentric rings and a cross-hatch of bars.
cv::Mat MakeManholeTexture() {
  constexpr int kSize = 256;
  cv::Mat t(kSize, kSize, CV_8UC4, Rgba(0.22, 0.21, 0.2));
  const cv::Point c(kSize / 2, kSize / 2);
  for (int i = 0; i < 14; ++i) {
    const int x = 9 + i * 17;
    cv::line(t, {x, 0}, {x, kSize}, Rgba(0.32, 0.31, 0.29), 5, cv::LINE_AA);
    cv::line(t, {0, x}, {kSize, x}, Rgba(0.32, 0.31, 0.29), 5, cv::LINE_AA);
  }
  cv::circle(t, c, 118, Rgba(0.36, 0.34, 0.31), 10, cv::LINE_AA);
  cv::circle(t, c, 60, Rgba(0.36, 0.34, 0.31), 8, cv::LINE_AA);
  cv::circle(t, c, 22, Rgba(0.18, 0.17, 0.16), cv::FILLED, cv::LINE_AA);
  return t;
}

}  // namespace

Model MakeConeModel(int segments) {
  Model model;
  model.name = "cone";
  Material orange;
  orange.base_color[0] = 0.95f;
  orange.base_color[1] = 0.35f;
  orange.base_color[2] = 0.05f;
  Material white;
  white.base_color[0] = white.base_color[1] = white.base_color[2] = 0.92f;
  Material base = orange;
  base.base_color[0] = 0.25f;
  base.base_color[1] = 0.25f;
  base.base_color[2] = 0.25f;
  model.materials = {orange, white, base};
  // Base plate.
  Model plate = MakeBoxModel({0.38, 0.38, 0.03}, {0.25, 0.25, 0.25});
  Primitive plate_prim = plate.primitives[0];
  plate_prim.material = 2;
  model.primitives.push_back(std::move(plate_prim));
  // Body: bands between heights, radius linear from 0.16 at z=0.03 to 0.025 at 0.75.
  const double z0 = 0.03, z1 = 0.75, r0 = 0.16, r1 = 0.025;
  const double bands[] = {z0, 0.35, 0.50, z1};
  const double slope = (r0 - r1) / (z1 - z0);
  const double nz = slope / std::sqrt(1 + slope * slope), nr = 1 / std::sqrt(1 + slope * slope);
  for (int b = 0; b < 3; ++b) {
    Primitive prim;
    prim.material = b == 1 ? 1 : 0;
    const double za = bands[b], zb = bands[b + 1];
    const double ra = r0 - slope * (za - z0), rb = r0 - slope * (zb - z0);
    for (int j = 0; j < segments; ++j) {
      const double a0 = 2 * M_PI * j / segments, a1 = 2 * M_PI * (j + 1) / segments;
      auto p = [](double r, double a, double z) {
        return Eigen::Vector3f(static_cast<float>(r * std::cos(a)), static_cast<float>(r * std::sin(a)), static_cast<float>(z));
      };
      auto n = [&](double a) {
        return Eigen::Vector3f(static_cast<float>(nr * std::cos(a)), static_cast<float>(nr * std::sin(a)), static_cast<float>(nz));
      };
      const Eigen::Vector2f t(0, 0);
      AddTriangle(prim, {p(ra, a0, za), p(ra, a1, za), p(rb, a1, zb)}, {n(a0), n(a1), n(a1)}, {t, t, t});
      AddTriangle(prim, {p(ra, a0, za), p(rb, a1, zb), p(rb, a0, zb)}, {n(a0), n(a1), n(a0)}, {t, t, t});
      if (b == 2) {
        const Eigen::Vector3f up(0, 0, 1);
        AddTriangle(prim, {p(0, 0, zb), p(rb, a0, zb), p(rb, a1, zb)}, {up, up, up}, {t, t, t});
      }
    }
    model.primitives.push_back(std::move(prim));
  }
  return model;
}


Model MakeChargingPadModel() {
  Builder b("charging_pad");
  const float hx = static_cast<float>(kPadLengthM / 2), hy = static_cast<float>(kPadWidthM / 2);
  const float h = static_cast<float>(kPadHeightM), bevel = 0.015f;
  b.Use(Named("housing", 0.16, 0.17, 0.18));
  // Bevelled sides from the footprint up to a top inset by `bevel`.
  const V3 lo[4] = {{-hx, -hy, 0}, {hx, -hy, 0}, {hx, hy, 0}, {-hx, hy, 0}};
  const V3 hi[4] = {{-hx + bevel, -hy + bevel, h}, {hx - bevel, -hy + bevel, h}, {hx - bevel, hy - bevel, h},
                    {-hx + bevel, hy - bevel, h}};
  for (int i = 0; i < 4; ++i) b.Quad(lo[i], lo[(i + 1) % 4], hi[(i + 1) % 4], hi[i]);
  Material top = Named("pad_top", 1, 1, 1);
  top.texture = 0;
  b.model().textures.push_back({MakePadTopTexture(), false});
  b.Use(top);
  // Texture column grows with x and row with y across the full footprint; the
  // top shows the part inside the bevel.
  auto uv = [&](const V3& p) { return V2((p.x() + hx) / (2 * hx), (p.y() + hy) / (2 * hy)); };
  b.Quad(hi[0], hi[1], hi[2], hi[3], uv(hi[0]), uv(hi[1]), uv(hi[2]), uv(hi[3]));
  return b.model();
}

Model MakeCarModel(const CarShape& s) {
  Builder b("car");
  const float L = static_cast<float>(s.length_m), W = static_cast<float>(s.width_m), H = static_cast<float>(s.height_m);
  const float x0 = -L / 2;  // rear bumper
  const float hw = W / 2;
  // Lower body: side profile in (x, z), extruded across the width.
  b.Use(Named("paint", s.paint_rgb[0], s.paint_rgb[1], s.paint_rgb[2]));
  const float belt = 0.62f * H;
  const std::vector<V2> body = {{x0 + 0.08f, 0.2f},        {x0 + L - 0.08f, 0.2f},      {x0 + L, 0.34f},
                                {x0 + L, 0.62f},           {x0 + L - 0.95f, belt},      {x0 + 0.06f, belt + 0.04f},
                                {x0, belt - 0.05f},        {x0, 0.34f}};
  b.Prism(body, 1, -hw + 0.03f, hw - 0.03f);
  // Glasshouse and roof.
  const float roof = H, cab_w = hw - 0.12f;
  const float a = x0 + 0.25f * L, bb = x0 + L - 1.15f;
  b.Use(Named("glass", 0.07, 0.09, 0.11));
  const std::vector<V2> cabin = {{a, belt}, {bb, belt}, {bb - 0.55f, roof - 0.04f}, {a + 0.25f, roof - 0.04f}};
  b.Prism(cabin, 1, -cab_w, cab_w);
  b.Use(Named("paint", s.paint_rgb[0], s.paint_rgb[1], s.paint_rgb[2]));
  b.Box(V3(a + 0.27f, -cab_w + 0.02f, roof - 0.04f), V3(bb - 0.57f, cab_w - 0.02f, roof));
  // Wheels.
  b.Use(Named("tyre", 0.04, 0.04, 0.045));
  const float r = 0.32f, tw = 0.21f;
  const float rear_axle = x0 + static_cast<float>(s.rear_overhang_m);
  for (float ax : {rear_axle, rear_axle + static_cast<float>(s.wheelbase_m)}) {
    for (float side : {-1.f, 1.f}) {
      b.Cylinder(V3(ax, side * (hw - tw), r), V3(ax, side * hw, r), r, 16);
    }
  }
  b.Use(Named("rim", 0.55, 0.56, 0.58));
  for (float ax : {rear_axle, rear_axle + static_cast<float>(s.wheelbase_m)}) {
    for (float side : {-1.f, 1.f}) b.Cylinder(V3(ax, side * hw, r), V3(ax, side * (hw + 0.005f), r), 0.19f, 12);
  }
  // Lights and plates.
  b.Use(Named("headlight", 0.95, 0.93, 0.85));
  for (float side : {-1.f, 1.f}) {
    b.Box(V3(x0 + L - 0.01f, side * (hw - 0.35f) - 0.2f, 0.55f), V3(x0 + L + 0.005f, side * (hw - 0.35f) + 0.2f, 0.62f));
  }
  b.Use(Named("taillight", 0.7, 0.04, 0.03));
  for (float side : {-1.f, 1.f}) {
    b.Box(V3(x0 - 0.005f, side * (hw - 0.3f) - 0.18f, belt - 0.16f), V3(x0 + 0.01f, side * (hw - 0.3f) + 0.18f, belt - 0.06f));
  }
  b.Use(Named("plate", 0.9, 0.9, 0.88));
  b.Box(V3(x0 + L - 0.005f, -0.26f, 0.36f), V3(x0 + L + 0.01f, 0.26f, 0.47f));
  b.Box(V3(x0 - 0.01f, -0.26f, 0.4f), V3(x0 + 0.005f, 0.26f, 0.51f));
  return b.model();
}

Model MakeCurbModel() {
  Builder b("curb");
  b.Use(Named("concrete", 0.62, 0.61, 0.58));
  const float hw = 0.075f, h = 0.12f, ch = 0.02f;
  b.Prism({{-hw, 0}, {hw, 0}, {hw, h}, {-hw + ch, h}, {-hw, h - ch}}, 0, -1.0f, 1.0f);
  return b.model();
}

Model MakeSpeedBumpModel() {
  Builder b("speed_bump");
  // Circular segment of chord 0.5 m and height 0.06 m.
  const float half = 0.25f, h = 0.06f;
  const float radius = (half * half + h * h) / (2 * h);
  constexpr int kSteps = 10;
  const float phi = std::asin(half / radius);
  // Counter-clockwise in (x, z) for a tidy fan: from +x over the top to -x.
  std::vector<V2> ccw = {{half, 0}};
  for (int i = 1; i < kSteps; ++i) {
    const float a = phi - 2 * phi * i / kSteps;
    ccw.emplace_back(radius * std::sin(a), h - radius + radius * std::cos(a));
  }
  ccw.emplace_back(-half, 0.f);
  b.Use(Named("paint", 0.85, 0.68, 0.05));
  constexpr int kStripes = 8;
  const float w = 2.0f / kStripes;
  for (int i = 0; i < kStripes; i += 2) b.Prism(ccw, 1, -1.0f + i * w, -1.0f + (i + 1) * w);
  b.Use(Named("black", 0.05, 0.05, 0.05));
  for (int i = 1; i < kStripes; i += 2) b.Prism(ccw, 1, -1.0f + i * w, -1.0f + (i + 1) * w);
  return b.model();
}

Model MakePedestrianModel() {
  Builder b("pedestrian");
  b.Use(Named("trousers", 0.1, 0.12, 0.2));
  for (float side : {-1.f, 1.f}) b.Box(V3(-0.07f, side * 0.1f - 0.065f, 0.0f), V3(0.07f, side * 0.1f + 0.065f, 0.88f));
  b.Use(Named("paint", 0.6, 0.12, 0.1));
  b.Box(V3(-0.11f, -0.2f, 0.86f), V3(0.11f, 0.2f, 1.45f));
  for (float side : {-1.f, 1.f}) b.Box(V3(-0.05f, side * 0.25f - 0.05f, 0.82f), V3(0.05f, side * 0.25f + 0.05f, 1.42f));
  b.Use(Named("skin", 0.78, 0.6, 0.48));
  b.Box(V3(-0.04f, -0.04f, 1.45f), V3(0.04f, 0.04f, 1.52f));
  b.Sphere(V3(0, 0, 1.63f), 0.115f, 16);
  b.Use(Named("shoes", 0.05, 0.04, 0.04));
  for (float side : {-1.f, 1.f}) b.Box(V3(-0.08f, side * 0.1f - 0.06f, 0.0f), V3(0.12f, side * 0.1f + 0.06f, 0.06f));
  return b.model();
}

Model MakeFenceModel() {
  Builder b("fence");
  b.Use(Named("paint", 0.25, 0.33, 0.22));
  for (float x : {-1.25f, 0.0f, 1.25f}) b.Box(V3(x - 0.04f, -0.04f, 0), V3(x + 0.04f, 0.04f, 1.1f));
  for (float z : {0.25f, 0.85f}) b.Box(V3(-1.25f, 0.04f, z), V3(1.25f, 0.08f, z + 0.07f));
  for (int i = 0; i < 20; ++i) {
    const float x = -1.2f + 0.125f * i + 0.02f;
    if (std::abs(x) < 0.06f) continue;
    b.Box(V3(x, 0.08f, 0.08f), V3(x + 0.07f, 0.1f, 1.02f));
  }
  return b.model();
}

Model MakeBollardModel(int segments) {
  Builder b("bollard");
  b.Use(Named("paint", 0.88, 0.7, 0.05));
  const float r = 0.1f;
  b.Cylinder(V3(0, 0, 0), V3(0, 0, 0.7f), r, segments);
  b.Cylinder(V3(0, 0, 0.78f), V3(0, 0, 0.88f), r, segments);
  b.Sphere(V3(0, 0, 0.88f), r * 0.999f, 12);
  b.Use(Named("band", 0.05, 0.05, 0.05));
  b.Cylinder(V3(0, 0, 0.7f), V3(0, 0, 0.78f), r, segments);
  return b.model();
}

Model MakeManholeModel() {
  Builder b("manhole");
  Material m = Named("iron", 1, 1, 1);
  m.texture = 0;
  b.model().textures.push_back({MakeManholeTexture(), false});
  b.Use(m);
  constexpr int kSegments = 48;
  const float r = 0.32f, z = 0.004f;
  for (int j = 0; j < kSegments; ++j) {
    const float a0 = 2 * kPi * j / kSegments, a1 = 2 * kPi * (j + 1) / kSegments;
    const V3 p0(r * std::cos(a0), r * std::sin(a0), z), p1(r * std::cos(a1), r * std::sin(a1), z);
    auto uv = [&](const V3& p) { return V2(0.5f + p.x() / (2 * r), 0.5f + p.y() / (2 * r)); };
    AddTriangle(b.prim(), V3(0, 0, z), p0, p1, V2(0.5f, 0.5f), uv(p0), uv(p1));
  }
  return b.model();
}

Model MakeRoadArrowModel() {
  Builder b("road_arrow");
  b.Use(Named("paint", 0.88, 0.88, 0.84));
  const float z = 0.003f;
  b.Quad(V3(-0.8f, -0.075f, z), V3(0.3f, -0.075f, z), V3(0.3f, 0.075f, z), V3(-0.8f, 0.075f, z));
  AddTriangle(b.prim(), V3(0.3f, -0.225f, z), V3(0.8f, 0.0f, z), V3(0.3f, 0.225f, z), V2(0, 0), V2(0, 0), V2(0, 0));
  return b.model();
}

const std::vector<GeneratedAsset>& GeneratedAssets() {
  static const std::vector<GeneratedAsset> kAssets = {
      {"cone.gltf", [] { return MakeConeModel(); }},
      {"charging_pad.gltf", [] { return MakeChargingPadModel(); }},
      {"car.gltf", [] { return MakeCarModel(); }},
      {"curb.gltf", [] { return MakeCurbModel(); }},
      {"speed_bump.gltf", [] { return MakeSpeedBumpModel(); }},
      {"pedestrian.gltf", [] { return MakePedestrianModel(); }},
      {"fence.gltf", [] { return MakeFenceModel(); }},
      {"bollard.gltf", [] { return MakeBollardModel(); }},
      {"manhole.gltf", [] { return MakeManholeModel(); }},
      {"road_arrow.gltf", [] { return MakeRoadArrowModel(); }},
  };
  return kAssets;
}

}  // namespace avm::sim
