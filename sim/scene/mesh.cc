#include "sim/scene/mesh.h"

namespace avm::sim {

Eigen::AlignedBox3d Model::Bounds() const {
  Eigen::AlignedBox3d box;
  for (const Primitive& prim : primitives) {
    for (const Vertex& v : prim.vertices) {
      box.extend(Eigen::Vector3d(v.position[0], v.position[1], v.position[2]));
    }
  }
  return box;
}

std::vector<Eigen::Vector3d> Model::Positions() const {
  std::vector<Eigen::Vector3d> out;
  for (const Primitive& prim : primitives) {
    for (const Vertex& v : prim.vertices) out.emplace_back(v.position[0], v.position[1], v.position[2]);
  }
  return out;
}

void AddTriangle(Primitive& prim, const Eigen::Vector3f (&p)[3], const Eigen::Vector3f (&n)[3],
                 const Eigen::Vector2f (&uv)[3]) {
  Eigen::Vector3f face = (p[1] - p[0]).cross(p[2] - p[0]);
  const float norm = face.norm();
  if (!(norm > 0)) return;  // degenerate: nothing to draw
  face /= norm;
  for (int i = 0; i < 3; ++i) {
    Vertex v{};
    for (int k = 0; k < 3; ++k) {
      v.position[k] = p[i][k];
      v.normal[k] = n[i][k];
      v.face_normal[k] = face[k];
    }
    v.uv[0] = uv[i][0];
    v.uv[1] = uv[i][1];
    prim.vertices.push_back(v);
  }
}

void AddTriangle(Primitive& prim, const Eigen::Vector3f& a, const Eigen::Vector3f& b,
                 const Eigen::Vector3f& c, const Eigen::Vector2f& uva, const Eigen::Vector2f& uvb,
                 const Eigen::Vector2f& uvc) {
  const Eigen::Vector3f face = (b - a).cross(c - a).normalized();
  AddTriangle(prim, {a, b, c}, {face, face, face}, {uva, uvb, uvc});
}

}  // namespace avm::sim
