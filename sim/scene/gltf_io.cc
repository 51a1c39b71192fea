#include "sim/scene/gltf_io.h"

#include <cstring>
#include <optional>
#include <stdexcept>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>
#include <tiny_gltf.h>

namespace avm::sim {
namespace {

// glTF is +Y up, +Z forward, +X left; the project is x forward, y left, z up.
Eigen::Matrix4d ProjectFromGltf() {
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  m(0, 2) = 1;  // x <- gltf z
  m(1, 0) = 1;  // y <- gltf x
  m(2, 1) = 1;  // z <- gltf y
  m(3, 3) = 1;
  return m;
}

[[noreturn]] void Fail(const std::string& path, const std::string& what) {
  throw std::runtime_error(path + ": glTF: " + what);
}

// Reads element i of a float accessor with `components` components.
class FloatAccessor {
 public:
  FloatAccessor(const tinygltf::Model& m, int index, int components, const std::string& path,
                const char* what) {
    if (index < 0 || index >= static_cast<int>(m.accessors.size())) Fail(path, std::string(what) + ": no accessor");
    const tinygltf::Accessor& a = m.accessors[index];
    if (a.componentType != TINYGLTF_COMPONENT_TYPE_FLOAT) Fail(path, std::string(what) + ": expected float components");
    if (tinygltf::GetNumComponentsInType(a.type) != components) Fail(path, std::string(what) + ": wrong component count");
    if (a.bufferView < 0) Fail(path, std::string(what) + ": sparse or empty accessors are not supported");
    const tinygltf::BufferView& view = m.bufferViews[a.bufferView];
    const tinygltf::Buffer& buffer = m.buffers[view.buffer];
    stride_ = a.ByteStride(view);
    count_ = a.count;
    components_ = components;
    data_ = buffer.data.data() + view.byteOffset + a.byteOffset;
    if (view.byteOffset + a.byteOffset + (count_ == 0 ? 0 : (count_ - 1) * stride_ + 4 * components) >
        buffer.data.size()) {
      Fail(path, std::string(what) + ": accessor runs past its buffer");
    }
  }
  size_t count() const { return count_; }
  float at(size_t i, int c) const {
    float v;
    std::memcpy(&v, data_ + i * stride_ + 4 * c, 4);
    return v;
  }

 private:
  const unsigned char* data_ = nullptr;
  size_t stride_ = 0, count_ = 0;
  int components_ = 0;
};

std::vector<uint32_t> ReadIndices(const tinygltf::Model& m, int index, size_t vertex_count,
                                  const std::string& path) {
  std::vector<uint32_t> out;
  if (index < 0) {
    for (uint32_t i = 0; i < vertex_count; ++i) out.push_back(i);
    return out;
  }
  const tinygltf::Accessor& a = m.accessors[index];
  const tinygltf::BufferView& view = m.bufferViews[a.bufferView];
  const tinygltf::Buffer& buffer = m.buffers[view.buffer];
  const size_t size = tinygltf::GetComponentSizeInBytes(a.componentType);
  const size_t stride = a.ByteStride(view);
  const unsigned char* base = buffer.data.data() + view.byteOffset + a.byteOffset;
  if (view.byteOffset + a.byteOffset + (a.count == 0 ? 0 : (a.count - 1) * stride + size) > buffer.data.size()) {
    Fail(path, "index accessor runs past its buffer");
  }
  for (size_t i = 0; i < a.count; ++i) {
    uint32_t v = 0;
    if (size == 1) v = base[i * stride];
    else if (size == 2) { uint16_t s; std::memcpy(&s, base + i * stride, 2); v = s; }
    else if (size == 4) std::memcpy(&v, base + i * stride, 4);
    else Fail(path, "unsupported index type");
    if (v >= vertex_count) Fail(path, "index " + std::to_string(v) + " out of range");
    out.push_back(v);
  }
  return out;
}

Eigen::Matrix4d NodeMatrix(const tinygltf::Node& n) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  if (n.matrix.size() == 16) {
    for (int i = 0; i < 16; ++i) m(i % 4, i / 4) = n.matrix[i];  // column-major
    return m;
  }
  Eigen::Affine3d t = Eigen::Affine3d::Identity();
  if (n.translation.size() == 3) t.translate(Eigen::Vector3d(n.translation[0], n.translation[1], n.translation[2]));
  if (n.rotation.size() == 4) t.rotate(Eigen::Quaterniond(n.rotation[3], n.rotation[0], n.rotation[1], n.rotation[2]));
  if (n.scale.size() == 3) t.scale(Eigen::Vector3d(n.scale[0], n.scale[1], n.scale[2]));
  return t.matrix();
}

void AddMesh(const tinygltf::Model& m, const tinygltf::Mesh& mesh, const Eigen::Matrix4d& world,
             int material_offset, const std::string& path, Model& out) {
  const Eigen::Matrix3d normal_matrix = world.topLeftCorner<3, 3>().inverse().transpose();
  for (const tinygltf::Primitive& p : mesh.primitives) {
    if (p.mode != TINYGLTF_MODE_TRIANGLES && p.mode != -1) {
      Fail(path, "mesh '" + mesh.name + "': only TRIANGLES primitives are supported (mode " + std::to_string(p.mode) + ")");
    }
    const auto pos_it = p.attributes.find("POSITION");
    if (pos_it == p.attributes.end()) Fail(path, "mesh '" + mesh.name + "': primitive without POSITION");
    const FloatAccessor pos(m, pos_it->second, 3, path, "POSITION");
    const auto nrm_it = p.attributes.find("NORMAL");
    const auto uv_it = p.attributes.find("TEXCOORD_0");
    std::optional<FloatAccessor> nrm, uv;
    if (nrm_it != p.attributes.end()) nrm.emplace(m, nrm_it->second, 3, path, "NORMAL");
    if (uv_it != p.attributes.end()) uv.emplace(m, uv_it->second, 2, path, "TEXCOORD_0");
    const std::vector<uint32_t> indices = ReadIndices(m, p.indices, pos.count(), path);
    Primitive prim;
    prim.material = p.material >= 0 ? material_offset + p.material : static_cast<int>(out.materials.size()) - 1;
    for (size_t t = 0; t + 2 < indices.size(); t += 3) {
      Eigen::Vector3f ps[3], ns[3];
      Eigen::Vector2f ts[3];
      for (int k = 0; k < 3; ++k) {
        const uint32_t i = indices[t + k];
        const Eigen::Vector4d h = world * Eigen::Vector4d(pos.at(i, 0), pos.at(i, 1), pos.at(i, 2), 1.0);
        ps[k] = h.head<3>().cast<float>();
        ts[k] = uv ? Eigen::Vector2f(uv->at(i, 0), uv->at(i, 1)) : Eigen::Vector2f::Zero();
        if (nrm) ns[k] = (normal_matrix * Eigen::Vector3d(nrm->at(i, 0), nrm->at(i, 1), nrm->at(i, 2))).normalized().cast<float>();
      }
      if (!nrm) {
        const Eigen::Vector3f face = (ps[1] - ps[0]).cross(ps[2] - ps[0]).normalized();
        ns[0] = ns[1] = ns[2] = face;
      }
      AddTriangle(prim, ps, ns, ts);
    }
    out.primitives.push_back(std::move(prim));
  }
}

void AddNode(const tinygltf::Model& m, int node_index, const Eigen::Matrix4d& parent, int material_offset,
             const std::string& path, Model& out, int depth) {
  if (depth > 64) Fail(path, "node hierarchy deeper than 64 (a cycle?)");
  if (node_index < 0 || node_index >= static_cast<int>(m.nodes.size())) Fail(path, "bad node index");
  const tinygltf::Node& n = m.nodes[node_index];
  const Eigen::Matrix4d world = parent * NodeMatrix(n);
  if (n.mesh >= 0) {
    if (n.mesh >= static_cast<int>(m.meshes.size())) Fail(path, "bad mesh index");
    AddMesh(m, m.meshes[n.mesh], world, material_offset, path, out);
  }
  for (int child : n.children) AddNode(m, child, world, material_offset, path, out, depth + 1);
}

}  // namespace

Model LoadGltfModel(const std::string& path) {
  tinygltf::TinyGLTF loader;
  tinygltf::Model m;
  std::string err, warn;
  const bool binary = path.size() > 4 && path.substr(path.size() - 4) == ".glb";
  const bool ok = binary ? loader.LoadBinaryFromFile(&m, &err, &warn, path)
                         : loader.LoadASCIIFromFile(&m, &err, &warn, path);
  if (!ok) Fail(path, err.empty() ? "cannot load" : err);
  Model out;
  out.name = path;
  for (const tinygltf::Image& image : m.images) {
    if (image.image.empty() || image.component < 3 || image.bits != 8) Fail(path, "image '" + image.name + "' is not 8-bit RGB(A)");
    cv::Mat src(image.height, image.width, image.component == 4 ? CV_8UC4 : CV_8UC3,
                const_cast<unsigned char*>(image.image.data()));
    cv::Mat rgba;
    if (image.component == 4) rgba = src.clone();
    else cv::cvtColor(src, rgba, cv::COLOR_RGB2RGBA);
    out.textures.push_back({rgba, true});
  }
  for (const tinygltf::Material& mat : m.materials) {
    Material mm;
    mm.name = mat.name;
    const auto& pbr = mat.pbrMetallicRoughness;
    for (int i = 0; i < 4 && i < static_cast<int>(pbr.baseColorFactor.size()); ++i) {
      mm.base_color[i] = static_cast<float>(pbr.baseColorFactor[i]);
    }
    if (pbr.baseColorTexture.index >= 0) {
      if (pbr.baseColorTexture.index >= static_cast<int>(m.textures.size())) Fail(path, "bad texture index");
      const tinygltf::Texture& tex = m.textures[pbr.baseColorTexture.index];
      mm.texture = tex.source;
      if (mm.texture < 0 || mm.texture >= static_cast<int>(out.textures.size())) Fail(path, "bad image index");
      if (tex.sampler >= 0 && tex.sampler < static_cast<int>(m.samplers.size()) &&
          m.samplers[tex.sampler].wrapS == TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE) {
        out.textures[mm.texture].repeat = false;
      }
    }
    out.materials.push_back(mm);
  }
  out.materials.push_back(Material{});  // default for primitives without a material
  const int scene = m.defaultScene >= 0 ? m.defaultScene : 0;
  if (m.scenes.empty()) {
    for (int i = 0; i < static_cast<int>(m.nodes.size()); ++i) AddNode(m, i, ProjectFromGltf(), 0, path, out, 0);
  } else {
    if (scene >= static_cast<int>(m.scenes.size())) Fail(path, "bad default scene");
    for (int node : m.scenes[scene].nodes) AddNode(m, node, ProjectFromGltf(), 0, path, out, 0);
  }
  if (out.primitives.empty()) Fail(path, "no triangles in the default scene");
  return out;
}

void SaveGltfModel(const Model& model, const std::string& path) {
  tinygltf::Model m;
  m.asset.version = "2.0";
  m.asset.generator = "avmbench make-assets";
  tinygltf::Buffer buffer;
  tinygltf::Mesh mesh;
  mesh.name = model.name;
  auto append = [&](const void* data, size_t bytes) {
    const size_t offset = buffer.data.size();
    buffer.data.resize(offset + bytes);
    std::memcpy(buffer.data.data() + offset, data, bytes);
    while (buffer.data.size() % 4) buffer.data.push_back(0);
    return offset;
  };
  for (const Texture& tex : model.textures) {
    tinygltf::Image image;
    image.width = tex.rgba.cols;
    image.height = tex.rgba.rows;
    image.component = 4;
    image.bits = 8;
    image.pixel_type = TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE;
    image.mimeType = "image/png";
    const cv::Mat rgba = tex.rgba.isContinuous() ? tex.rgba : tex.rgba.clone();
    image.image.assign(rgba.data, rgba.data + rgba.total() * 4);
    m.images.push_back(image);
    tinygltf::Sampler sampler;
    sampler.wrapS = sampler.wrapT = tex.repeat ? TINYGLTF_TEXTURE_WRAP_REPEAT : TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE;
    sampler.minFilter = TINYGLTF_TEXTURE_FILTER_LINEAR_MIPMAP_LINEAR;
    sampler.magFilter = TINYGLTF_TEXTURE_FILTER_LINEAR;
    m.samplers.push_back(sampler);
    tinygltf::Texture t;
    t.source = static_cast<int>(m.images.size()) - 1;
    t.sampler = static_cast<int>(m.samplers.size()) - 1;
    m.textures.push_back(t);
  }
  for (const Material& mat : model.materials) {
    tinygltf::Material gm;
    gm.name = mat.name;
    if (mat.texture >= 0) gm.pbrMetallicRoughness.baseColorTexture.index = mat.texture;
    gm.pbrMetallicRoughness.baseColorFactor = {mat.base_color[0], mat.base_color[1], mat.base_color[2], mat.base_color[3]};
    gm.pbrMetallicRoughness.metallicFactor = 0.0;
    gm.pbrMetallicRoughness.roughnessFactor = 0.8;
    gm.doubleSided = true;
    m.materials.push_back(gm);
  }
  for (const Primitive& prim : model.primitives) {
    std::vector<float> pos, nrm, uv;
    Eigen::Vector3f lo(1e30f, 1e30f, 1e30f), hi(-1e30f, -1e30f, -1e30f);
    const Eigen::Matrix3f gltf_from_project = ProjectFromGltf().topLeftCorner<3, 3>().transpose().cast<float>();
    for (const Vertex& v : prim.vertices) {
      const Eigen::Vector3f p = gltf_from_project * Eigen::Vector3f(v.position[0], v.position[1], v.position[2]);
      const Eigen::Vector3f n = gltf_from_project * Eigen::Vector3f(v.normal[0], v.normal[1], v.normal[2]);
      for (int k = 0; k < 3; ++k) {
        pos.push_back(p[k]);
        nrm.push_back(n[k]);
        lo[k] = std::min(lo[k], p[k]);
        hi[k] = std::max(hi[k], p[k]);
      }
      uv.push_back(v.uv[0]);
      uv.push_back(v.uv[1]);
    }
    tinygltf::Primitive gp;
    gp.mode = TINYGLTF_MODE_TRIANGLES;
    gp.material = prim.material;
    const std::pair<const char*, std::vector<float>*> attrs[] = {{"POSITION", &pos}, {"NORMAL", &nrm}, {"TEXCOORD_0", &uv}};
    for (const auto& [name, data] : attrs) {
      tinygltf::BufferView view;
      view.buffer = 0;
      view.byteLength = data->size() * sizeof(float);
      view.byteOffset = append(data->data(), view.byteLength);
      view.target = TINYGLTF_TARGET_ARRAY_BUFFER;
      m.bufferViews.push_back(view);
      tinygltf::Accessor a;
      a.bufferView = static_cast<int>(m.bufferViews.size()) - 1;
      a.componentType = TINYGLTF_COMPONENT_TYPE_FLOAT;
      a.count = prim.vertices.size();
      a.type = std::string(name) == "TEXCOORD_0" ? TINYGLTF_TYPE_VEC2 : TINYGLTF_TYPE_VEC3;
      if (std::string(name) == "POSITION") {
        a.minValues = {lo[0], lo[1], lo[2]};
        a.maxValues = {hi[0], hi[1], hi[2]};
      }
      m.accessors.push_back(a);
      gp.attributes[name] = static_cast<int>(m.accessors.size()) - 1;
    }
    mesh.primitives.push_back(gp);
  }
  m.buffers.push_back(buffer);
  m.meshes.push_back(mesh);
  tinygltf::Node node;
  node.mesh = 0;
  node.name = model.name;
  m.nodes.push_back(node);
  tinygltf::Scene scene;
  scene.nodes = {0};
  m.scenes.push_back(scene);
  m.defaultScene = 0;
  tinygltf::TinyGLTF writer;
  if (!writer.WriteGltfSceneToFile(&m, path, /*embedImages=*/true, /*embedBuffers=*/true,
                                   /*prettyPrint=*/false, /*writeBinary=*/false)) {
    throw std::runtime_error(path + ": cannot write glTF");
  }
}

}  // namespace avm::sim
