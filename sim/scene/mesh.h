#pragma once
// CPU-side scene geometry: triangle soups with per-triangle planes, materials, textures.

#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

namespace avm::sim {

// One vertex of an un-welded triangle list. face_normal is the triangle's own
// plane normal (identical on its three vertices), which lets the renderer store
// the exact plane of every surface texel and recover exact distances along rays.
struct Vertex {
  float position[3];
  float normal[3];       // shading normal
  float uv[2];
  float face_normal[3];  // geometric normal of the triangle
};

// An RGBA8 texture (cv::Mat CV_8UC4 in R, G, B, A order), mipmapped on upload.
struct Texture {
  cv::Mat rgba;
  bool repeat = true;  // wrap (roads) or clamp (decals, targets)
};

struct Material {
  std::string name;                    // "paint" marks the parts a scenario may recolour
  float base_color[4] = {1, 1, 1, 1};  // linear RGBA multiplier
  int texture = -1;                    // index into Model::textures, -1 for none
  bool unlit = false;                  // ignore lighting (calibration markers)
};

struct Primitive {
  std::vector<Vertex> vertices;  // 3 per triangle
  int material = 0;              // index into Model::materials
};

// A renderable model in its own local frame.
struct Model {
  std::string name;
  std::vector<Primitive> primitives;
  std::vector<Material> materials;
  std::vector<Texture> textures;

  // Axis-aligned bounds of all vertices in the local frame.
  Eigen::AlignedBox3d Bounds() const;
  // All vertex positions (local frame).
  std::vector<Eigen::Vector3d> Positions() const;
};

// Appends triangle (a, b, c) with counter-clockwise winding seen from outside.
void AddTriangle(Primitive& prim, const Eigen::Vector3f& a, const Eigen::Vector3f& b,
                 const Eigen::Vector3f& c, const Eigen::Vector2f& uva, const Eigen::Vector2f& uvb,
                 const Eigen::Vector2f& uvc);
// Same with explicit shading normals.
void AddTriangle(Primitive& prim, const Eigen::Vector3f (&p)[3], const Eigen::Vector3f (&n)[3],
                 const Eigen::Vector2f (&uv)[3]);

}  // namespace avm::sim
