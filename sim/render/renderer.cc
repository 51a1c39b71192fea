#include "sim/render/renderer.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <optional>
#include <stdexcept>

#include <glm/glm.hpp>
#include <glm/gtc/matrix_transform.hpp>

#include "sim/gl/gl.h"
#include "sim/gl/gl_util.h"
#include "sim/render/shaders.h"

namespace avm::sim {
namespace {

constexpr double kNear = 0.02;   // [m]
constexpr double kFar = 400.0;   // [m]
constexpr int kScissorMargin = 20;  // texels kept around each face's used area (mip footprint)
constexpr int kFaceLevels = 4;      // mip levels of the face colour; the lens never needs coarser
constexpr int kGuardPx = 24;        // guard band around every face [texels]
constexpr int kShadowPx = 2048;     // shadow map size [texels]
constexpr double kShadowHalfM = 14.0;  // the shadow map covers +-this around the car [m]

// A GL-ready 4x4 float matrix from Eigen (column-major, as GL wants).
struct Mat4f {
  float m[16];
};
Mat4f ToGl(const Eigen::Matrix4d& in) {
  Mat4f out;
  const Eigen::Matrix4f f = in.cast<float>();
  std::memcpy(out.m, f.data(), sizeof(out.m));
  return out;
}
Eigen::Matrix4d FromGlm(const glm::dmat4& g) {
  Eigen::Matrix4d m;
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 4; ++r) m(r, c) = g[c][r];
  return m;
}

// The six cube faces in GL order, as eye matrices in cube space (the camera's
// OpenCV frame), following the GL cube-map face orientation table.
Eigen::Matrix4d FaceView(int face) {
  static const glm::dvec3 kTarget[6] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  static const glm::dvec3 kUp[6] = {{0, -1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}, {0, -1, 0}, {0, -1, 0}};
  return FromGlm(glm::lookAt(glm::dvec3(0), kTarget[face], kUp[face]));
}

// The cube face a direction points into: its major axis, in GL order (+x, -x, +y, -y, +z, -z).
int CubeFace(const Eigen::Vector3d& d) {
  const double ax = std::abs(d.x()), ay = std::abs(d.y()), az = std::abs(d.z());
  if (ax >= ay && ax >= az) return d.x() > 0 ? 0 : 1;
  if (ay >= az) return d.y() > 0 ? 2 : 3;
  return d.z() > 0 ? 4 : 5;
}

// Texture coordinates (s, t) in [0, 1] of a direction on a given face (GL spec
// table 8.19; the direction need not point into that face, which the finite
// differences across a pixel use).
Eigen::Vector2d FaceCoords(int face, const Eigen::Vector3d& d) {
  double sc, tc, ma;
  switch (face) {
    case 0: sc = -d.z(); tc = -d.y(); ma = d.x(); break;
    case 1: sc = d.z(); tc = -d.y(); ma = -d.x(); break;
    case 2: sc = d.x(); tc = d.z(); ma = d.y(); break;
    case 3: sc = d.x(); tc = -d.z(); ma = -d.y(); break;
    case 4: sc = d.x(); tc = -d.y(); ma = d.z(); break;
    default: sc = -d.x(); tc = -d.y(); ma = -d.z(); break;
  }
  return {0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0)};
}

struct GpuPrimitive {
  GlVertexArray vao;
  GlBuffer vbo;
  GLsizei count = 0;
  Material material;
  int texture = -1;  // index into GpuModel::textures
};

struct GpuModel {
  std::vector<GpuPrimitive> primitives;
  std::vector<GlTexture> textures;
};

struct CameraTarget {
  int width = 0, height = 0;
  GlTexture rays, lut;  // RGBA32F
  GlTexture color, distance, id;
  GlFramebuffer fbo;
  std::array<std::array<int, 4>, 6> scissor{};  // x, y, w, h per face; w = 0: face unused
};

struct TopViewTarget {
  GlTexture color, id;
  GlRenderbuffer depth;
  GlFramebuffer fbo;
};

GlTexture UploadTexture(const Texture& tex, int anisotropy) {
  GlTexture t = MakeTexture(GL_TEXTURE_2D);
  const int w = tex.rgba.cols, h = tex.rgba.rows;
  const int levels = 1 + static_cast<int>(std::floor(std::log2(std::max(w, h))));
  glTextureStorage2D(t.get(), levels, GL_RGBA8, w, h);
  const cv::Mat rgba = tex.rgba.isContinuous() ? tex.rgba : tex.rgba.clone();
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
  glTextureSubImage2D(t.get(), 0, 0, 0, w, h, GL_RGBA, GL_UNSIGNED_BYTE, rgba.data);
  glGenerateTextureMipmap(t.get());
  glTextureParameteri(t.get(), GL_TEXTURE_MIN_FILTER, GL_LINEAR_MIPMAP_LINEAR);
  glTextureParameteri(t.get(), GL_TEXTURE_MAG_FILTER, GL_LINEAR);
  const GLint wrap = tex.repeat ? GL_REPEAT : GL_CLAMP_TO_EDGE;
  glTextureParameteri(t.get(), GL_TEXTURE_WRAP_S, wrap);
  glTextureParameteri(t.get(), GL_TEXTURE_WRAP_T, wrap);
  glTextureParameterf(t.get(), GL_TEXTURE_MAX_ANISOTROPY, static_cast<float>(anisotropy));
  return t;
}

GpuModel UploadModel(const Model& model, int anisotropy) {
  GpuModel g;
  for (const Texture& t : model.textures) g.textures.push_back(UploadTexture(t, anisotropy));
  for (const Primitive& p : model.primitives) {
    if (p.vertices.empty()) continue;
    GpuPrimitive gp;
    gp.vao = MakeVertexArray();
    gp.vbo = MakeBuffer();
    glNamedBufferStorage(gp.vbo.get(), static_cast<GLsizeiptr>(p.vertices.size() * sizeof(Vertex)),
                         p.vertices.data(), 0);
    glVertexArrayVertexBuffer(gp.vao.get(), 0, gp.vbo.get(), 0, sizeof(Vertex));
    const GLuint offsets[4] = {offsetof(Vertex, position), offsetof(Vertex, normal), offsetof(Vertex, uv),
                               offsetof(Vertex, face_normal)};
    const GLint sizes[4] = {3, 3, 2, 3};
    for (GLuint a = 0; a < 4; ++a) {
      glEnableVertexArrayAttrib(gp.vao.get(), a);
      glVertexArrayAttribFormat(gp.vao.get(), a, sizes[a], GL_FLOAT, GL_FALSE, offsets[a]);
      glVertexArrayAttribBinding(gp.vao.get(), a, 0);
    }
    gp.count = static_cast<GLsizei>(p.vertices.size());
    gp.material = p.material >= 0 && p.material < static_cast<int>(model.materials.size())
                      ? model.materials[p.material]
                      : Material{};
    gp.texture = gp.material.texture;
    g.primitives.push_back(std::move(gp));
  }
  return g;
}

}  // namespace

RendererOptions RendererOptions::From(const RenderSpec& spec) {
  RendererOptions o;
  o.cube_face_px = spec.cube_face_px;
  o.anisotropy = spec.anisotropy;
  o.sky_rgb = spec.sky_rgb;
  return o;
}

struct Renderer::Impl {
  GlContext& context;
  const World& world;
  Rig rig;
  LightingSpec lighting;
  RendererOptions options;

  GlProgram scene_program, lookup_program, depth_program;
  GpuModel ego;
  bool has_ego = false;
  GlTexture shadow_map;
  GlFramebuffer shadow_fbo;
  Eigen::Matrix4d light_from_world = Eigen::Matrix4d::Identity();
  struct ShadowKey {
    Eigen::Matrix4d pose;
    double t;
    bool ego;
  };
  std::optional<ShadowKey> shadow_key;  // what the map was drawn for
  GlVertexArray empty_vao;
  GpuModel ground;
  std::vector<GpuModel> objects;

  int face_px = 0;       // texels per face inside the guard band
  int face_size = 0;     // texels per face with the guard band
  double extent = 1.0;   // half-extent of a face frustum in tan units (1 = 45 degrees)
  int atlas_w = 0, atlas_h = 0;                // 3 x 2 tiles of face_size
  GlTexture face_color, face_plane, face_id;  // atlases
  GlRenderbuffer face_depth;
  GlFramebuffer face_fbo;
  std::array<CameraTarget, 4> cameras;
  std::map<std::pair<int, int>, TopViewTarget> topviews;

  struct SceneUniforms {
    GLint clip_from_object, cam_from_object, cam_normal_from_object, world_from_object,
        world_normal_from_object, base_color, has_texture, texture, unlit, sun, sun_strength, ambient,
        eye, id, shadows, light_from_world, shadow_map;
  } su{};

  Impl(GlContext& ctx, const World& w, const Rig& r, const LightingSpec& l, const RendererOptions& o)
      : context(ctx), world(w), rig(r), lighting(l), options(o) {
    context.MakeCurrent();
    rig.Check();
    scene_program = CompileProgram("scene", shaders::kSceneVertex, shaders::kSceneFragment);
    lookup_program = CompileProgram("lookup", shaders::kLookupVertex, shaders::kLookupFragment);
    const GLuint sp = scene_program.get();
    su = {glGetUniformLocation(sp, "u_clip_from_object"), glGetUniformLocation(sp, "u_cam_from_object"),
          glGetUniformLocation(sp, "u_cam_normal_from_object"), glGetUniformLocation(sp, "u_world_from_object"),
          glGetUniformLocation(sp, "u_world_normal_from_object"), glGetUniformLocation(sp, "u_base_color"),
          glGetUniformLocation(sp, "u_has_texture"), glGetUniformLocation(sp, "u_texture"),
          glGetUniformLocation(sp, "u_unlit"), glGetUniformLocation(sp, "u_sun_world"),
          glGetUniformLocation(sp, "u_sun_strength"), glGetUniformLocation(sp, "u_ambient"),
          glGetUniformLocation(sp, "u_eye_world"), glGetUniformLocation(sp, "u_id"),
          glGetUniformLocation(sp, "u_shadows"), glGetUniformLocation(sp, "u_light_from_world"),
          glGetUniformLocation(sp, "u_shadow_map")};
    depth_program = CompileProgram("depth", shaders::kDepthVertex, shaders::kDepthFragment);
    empty_vao = MakeVertexArray();
    ground = UploadModel(world.ground, options.anisotropy);
    for (const Model& m : world.object_models) objects.push_back(UploadModel(m, options.anisotropy));
    if (world.ego_body) {
      ego = UploadModel(*world.ego_body, options.anisotropy);
      has_ego = true;
    }
    SetUpShadows();
    SetUpFaces();
    for (CameraId id : kAllCameras) SetUpCamera(id);
    CheckGl("Renderer setup");
  }

  // One face size for all six: a face of N texels spans N/2 texels per radian at
  // its centre, and the lens centre spans f px/rad, so N = 2 f keeps the image
  // centre as sharp as the lens allows. (Known limit: towards 90 degrees a
  // fisheye is denser tangentially, f theta_d / sin theta = 1.6 f for the default
  // lens, so the extreme periphery is up to 1.6x undersampled across the radius;
  // render.cube_face_px raises N where that matters.)
  // The faces are tiles of one 3 x 2 atlas, each a 90-degree view along a cube
  // axis widened by a guard band, so that filtering and mip levels near a face
  // edge never read a neighbouring tile, and one mipmap pass serves all faces.
  void SetUpFaces() {
    double centre = 0;
    for (const RigCamera& c : rig.cameras) centre = std::max({centre, c.lens.fx, c.lens.fy});
    const int n = options.cube_face_px > 0 ? options.cube_face_px
                                           : std::clamp(static_cast<int>(std::ceil(2.0 * centre / 32.0)) * 32, 32, 4096);
    face_px = n;
    face_size = n + 2 * kGuardPx;
    extent = 1.0 + 2.0 * kGuardPx / n;
    atlas_w = 3 * face_size;
    atlas_h = 2 * face_size;
    face_color = MakeTexture(GL_TEXTURE_2D);
    glTextureStorage2D(face_color.get(), kFaceLevels, GL_RGBA8, atlas_w, atlas_h);
    glTextureParameteri(face_color.get(), GL_TEXTURE_MIN_FILTER, GL_LINEAR_MIPMAP_LINEAR);
    glTextureParameteri(face_color.get(), GL_TEXTURE_MAG_FILTER, GL_LINEAR);
    face_plane = MakeTexture(GL_TEXTURE_2D);
    glTextureStorage2D(face_plane.get(), 1, GL_RGBA32F, atlas_w, atlas_h);
    face_id = MakeTexture(GL_TEXTURE_2D);
    glTextureStorage2D(face_id.get(), 1, GL_R16UI, atlas_w, atlas_h);
    for (GLuint t : {face_color.get(), face_plane.get(), face_id.get()}) {
      glTextureParameteri(t, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
      glTextureParameteri(t, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
    }
    // Truth is point-sampled; integer textures are incomplete with any linear filter.
    for (GLuint t : {face_plane.get(), face_id.get()}) {
      glTextureParameteri(t, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
      glTextureParameteri(t, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
    }
    face_depth = MakeRenderbuffer();
    glNamedRenderbufferStorage(face_depth.get(), GL_DEPTH_COMPONENT32F, atlas_w, atlas_h);
    face_fbo = MakeFramebuffer();
    glNamedFramebufferRenderbuffer(face_fbo.get(), GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, face_depth.get());
    glNamedFramebufferTexture(face_fbo.get(), GL_COLOR_ATTACHMENT0, face_color.get(), 0);
    glNamedFramebufferTexture(face_fbo.get(), GL_COLOR_ATTACHMENT1, face_plane.get(), 0);
    glNamedFramebufferTexture(face_fbo.get(), GL_COLOR_ATTACHMENT2, face_id.get(), 0);
    const GLenum bufs[3] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1, GL_COLOR_ATTACHMENT2};
    glNamedFramebufferDrawBuffers(face_fbo.get(), 3, bufs);
  }

  void SetUpShadows() {
    shadow_map = MakeTexture(GL_TEXTURE_2D);
    glTextureStorage2D(shadow_map.get(), 1, GL_DEPTH_COMPONENT32F, kShadowPx, kShadowPx);
    glTextureParameteri(shadow_map.get(), GL_TEXTURE_MIN_FILTER, GL_LINEAR);
    glTextureParameteri(shadow_map.get(), GL_TEXTURE_MAG_FILTER, GL_LINEAR);
    glTextureParameteri(shadow_map.get(), GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
    glTextureParameteri(shadow_map.get(), GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
    glTextureParameteri(shadow_map.get(), GL_TEXTURE_COMPARE_MODE, GL_COMPARE_REF_TO_TEXTURE);
    glTextureParameteri(shadow_map.get(), GL_TEXTURE_COMPARE_FUNC, GL_LEQUAL);
    shadow_fbo = MakeFramebuffer();
    glNamedFramebufferTexture(shadow_fbo.get(), GL_DEPTH_ATTACHMENT, shadow_map.get(), 0);
    glNamedFramebufferDrawBuffer(shadow_fbo.get(), GL_NONE);
  }

  bool ShadowsOn() const { return lighting.shadows && lighting.sun_strength > 0 && (has_ego || !objects.empty()); }

  // The sun's depth map of every caster (objects and the ego car; the flat ground
  // casts nothing), orthographic over a box around the car; redrawn only when
  // the pose or time changes.
  void UpdateShadows(const Eigen::Isometry3d& world_from_vehicle, double t, bool with_ego) {
    if (!ShadowsOn()) return;
    if (shadow_key && shadow_key->pose == world_from_vehicle.matrix() && shadow_key->t == t && shadow_key->ego == with_ego) return;
    shadow_key = ShadowKey{world_from_vehicle.matrix(), t, with_ego};
    const Eigen::Vector3d sun = lighting.SunDirectionInWorld();
    const Eigen::Vector3d centre(world_from_vehicle.translation().x(), world_from_vehicle.translation().y(), 0.0);
    constexpr double kDistance = 60.0;
    // The light's view is fixed to the world (looking at the origin along the
    // sun), and the map's window follows the car in whole texels: a window that
    // slid continuously with the car would re-quantise every shadow edge each
    // frame, so static shadows would shimmer by a fraction of a texel (about
    // 1 cm), which the ego-motion tracks as motion.
    const Eigen::Vector3d eye = kDistance * sun;
    const glm::dvec3 up = std::abs(sun.z()) > 0.99 ? glm::dvec3(1, 0, 0) : glm::dvec3(0, 0, 1);
    const Eigen::Matrix4d view = FromGlm(glm::lookAt(glm::dvec3(eye.x(), eye.y(), eye.z()), glm::dvec3(0, 0, 0), up));
    const Eigen::Vector4d c = view * Eigen::Vector4d(centre.x(), centre.y(), centre.z(), 1.0);
    const double h = kShadowHalfM;
    const double texel = 2.0 * h / kShadowPx;
    const double cx = std::round(c.x() / texel) * texel, cy = std::round(c.y() / texel) * texel;
    const double depth = -c.z();  // of the car's ground point along the view
    // +-h across the sun's direction on the ground, +-h / sin(elevation) along it.
    const Eigen::Matrix4d proj = FromGlm(glm::ortho(cx - h, cx + h, cy - h, cy + h, depth - kDistance + 1.0, depth + kDistance));
    const Eigen::Matrix4d clip_from_world = proj * view;
    Eigen::Matrix4d bias = Eigen::Matrix4d::Identity() * 0.5;
    bias(3, 3) = 1.0;
    bias.block<3, 1>(0, 3) = Eigen::Vector3d::Constant(0.5);
    light_from_world = bias * clip_from_world;

    glBindFramebuffer(GL_FRAMEBUFFER, shadow_fbo.get());
    glViewport(0, 0, kShadowPx, kShadowPx);
    glEnable(GL_DEPTH_TEST);
    glDepthFunc(GL_LESS);
    glDisable(GL_SCISSOR_TEST);
    const float one = 1.f;
    glClearBufferfv(GL_DEPTH, 0, &one);
    glEnable(GL_POLYGON_OFFSET_FILL);
    glPolygonOffset(1.5f, 2.0f);
    glUseProgram(depth_program.get());
    const GLint loc = glGetUniformLocation(depth_program.get(), "u_clip_from_object");
    auto draw = [&](const GpuModel& model, const Eigen::Isometry3d& world_from_object) {
      const Mat4f m = ToGl(clip_from_world * world_from_object.matrix());
      glUniformMatrix4fv(loc, 1, GL_FALSE, m.m);
      for (const GpuPrimitive& p : model.primitives) {
        glBindVertexArray(p.vao.get());
        glDrawArrays(GL_TRIANGLES, 0, p.count);
      }
    };
    for (size_t i = 0; i < objects.size(); ++i) draw(objects[i], world.objects[i].WorldFromObjectAt(t));
    if (has_ego && with_ego) draw(ego, world_from_vehicle * world.vehicle_from_ego_body);
    glDisable(GL_POLYGON_OFFSET_FILL);
  }

  void BindShadows() {
    const bool on = ShadowsOn();
    glUniform1i(su.shadows, on ? 1 : 0);
    glUniform1i(su.shadow_map, 1);
    const Mat4f m = ToGl(light_from_world);
    glUniformMatrix4fv(su.light_from_world, 1, GL_FALSE, m.m);
    glBindTextureUnit(1, shadow_map.get());
  }

  // Lower-left texel of face f's tile in the atlas.
  Eigen::Vector2i TileOrigin(int f) const { return {(f % 3) * face_size, (f / 3) * face_size}; }

  // Texture coordinates (in [0, 1] over the guarded face) of a direction on face f.
  Eigen::Vector2d FaceTexCoords(int f, const Eigen::Vector3d& d) const {
    const Eigen::Vector2d ab = FaceCoords(f, d) * 2.0 - Eigen::Vector2d::Ones();  // in [-1, 1] inside the face
    return {0.5 * (ab.x() / extent + 1.0), 0.5 * (ab.y() / extent + 1.0)};
  }

  void SetUpCamera(CameraId id) {
    const KannalaBrandtCamera& lens = rig.camera(id).lens;
    CameraTarget& c = cameras[Index(id)];
    c.width = lens.width;
    c.height = lens.height;
    const size_t n = static_cast<size_t>(c.width) * c.height;
    std::vector<std::optional<Eigen::Vector3d>> unit(n);
    for (int v = 0; v < c.height; ++v) {
      for (int u = 0; u < c.width; ++u) unit[static_cast<size_t>(v) * c.width + u] = lens.Unproject(Eigen::Vector2d(u, v));
    }
    // rays: xyz the unit ray, w 1 inside the lens. lut: face, s, t in the atlas, and
    // the mip level the pixel's footprint needs (GL's rho from the neighbours' rays).
    std::vector<float> rays(n * 4, 0.f), lut(n * 4, 0.f);
    const Eigen::Vector2d size(face_size, face_size);
    std::array<std::array<double, 4>, 6> box;  // s0, t0, s1, t1
    for (auto& b : box) b = {2, 2, -1, -1};
    for (int v = 0; v < c.height; ++v) {
      for (int u = 0; u < c.width; ++u) {
        const size_t i = static_cast<size_t>(v) * c.width + u;
        const auto& ray = unit[i];
        if (!ray) continue;
        const int f = CubeFace(*ray);
        const Eigen::Vector2d st = FaceTexCoords(f, *ray);
        const Eigen::Vector2d atlas = (TileOrigin(f).cast<double>() + st * face_size).cwiseQuotient(Eigen::Vector2d(atlas_w, atlas_h));
        double rho = 0;
        for (const auto& [du, dv] : {std::pair{1, 0}, std::pair{0, 1}}) {
          int nu = u + du, nv = v + dv;
          if (nu >= c.width || nv >= c.height || !unit[static_cast<size_t>(nv) * c.width + nu]) {
            nu = u - du;
            nv = v - dv;
          }
          if (nu < 0 || nv < 0 || !unit[static_cast<size_t>(nv) * c.width + nu]) continue;
          const Eigen::Vector2d d = FaceTexCoords(f, *unit[static_cast<size_t>(nv) * c.width + nu]) - st;
          rho = std::max(rho, d.cwiseProduct(size).norm());
        }
        const double lod = rho > 0 ? std::clamp(std::log2(rho), 0.0, kFaceLevels - 1.0) : 0.0;
        rays[i * 4 + 0] = static_cast<float>(ray->x());
        rays[i * 4 + 1] = static_cast<float>(ray->y());
        rays[i * 4 + 2] = static_cast<float>(ray->z());
        rays[i * 4 + 3] = 1.f;
        lut[i * 4 + 0] = static_cast<float>(f);
        lut[i * 4 + 1] = static_cast<float>(atlas.x());
        lut[i * 4 + 2] = static_cast<float>(atlas.y());
        lut[i * 4 + 3] = static_cast<float>(lod);
        box[f] = {std::min(box[f][0], st.x()), std::min(box[f][1], st.y()), std::max(box[f][2], st.x()),
                  std::max(box[f][3], st.y())};
      }
    }
    for (int f = 0; f < 6; ++f) {
      if (box[f][2] < box[f][0]) {
        c.scissor[f] = {0, 0, 0, 0};
        continue;
      }
      const int x0 = std::max(0, static_cast<int>(std::floor(box[f][0] * face_size)) - kScissorMargin);
      const int y0 = std::max(0, static_cast<int>(std::floor(box[f][1] * face_size)) - kScissorMargin);
      const int x1 = std::min(face_size, static_cast<int>(std::ceil(box[f][2] * face_size)) + kScissorMargin);
      const int y1 = std::min(face_size, static_cast<int>(std::ceil(box[f][3] * face_size)) + kScissorMargin);
      c.scissor[f] = {TileOrigin(f).x() + x0, TileOrigin(f).y() + y0, x1 - x0, y1 - y0};
    }
    c.rays = MakeTexture(GL_TEXTURE_2D);
    glTextureStorage2D(c.rays.get(), 1, GL_RGBA32F, c.width, c.height);
    glTextureSubImage2D(c.rays.get(), 0, 0, 0, c.width, c.height, GL_RGBA, GL_FLOAT, rays.data());
    c.lut = MakeTexture(GL_TEXTURE_2D);
    glTextureStorage2D(c.lut.get(), 1, GL_RGBA32F, c.width, c.height);
    glTextureSubImage2D(c.lut.get(), 0, 0, 0, c.width, c.height, GL_RGBA, GL_FLOAT, lut.data());
    c.color = MakeTexture(GL_TEXTURE_2D);
    glTextureStorage2D(c.color.get(), 1, GL_RGBA8, c.width, c.height);
    c.distance = MakeTexture(GL_TEXTURE_2D);
    glTextureStorage2D(c.distance.get(), 1, GL_R32F, c.width, c.height);
    c.id = MakeTexture(GL_TEXTURE_2D);
    glTextureStorage2D(c.id.get(), 1, GL_R16UI, c.width, c.height);
    c.fbo = MakeFramebuffer();
    glNamedFramebufferTexture(c.fbo.get(), GL_COLOR_ATTACHMENT0, c.color.get(), 0);
    glNamedFramebufferTexture(c.fbo.get(), GL_COLOR_ATTACHMENT1, c.distance.get(), 0);
    glNamedFramebufferTexture(c.fbo.get(), GL_COLOR_ATTACHMENT2, c.id.get(), 0);
    const GLenum bufs[3] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1, GL_COLOR_ATTACHMENT2};
    glNamedFramebufferDrawBuffers(c.fbo.get(), 3, bufs);
  }

  void SetLighting(const Eigen::Vector4d& eye) {
    const Eigen::Vector3f sun = lighting.SunDirectionInWorld().cast<float>();
    glUniform3f(su.sun, sun.x(), sun.y(), sun.z());
    glUniform1f(su.sun_strength, static_cast<float>(lighting.sun_strength));
    glUniform1f(su.ambient, static_cast<float>(lighting.ambient));
    glUniform4f(su.eye, static_cast<float>(eye.x()), static_cast<float>(eye.y()), static_cast<float>(eye.z()),
                static_cast<float>(eye.w()));
  }

  void DrawModel(const GpuModel& model, uint16_t id, const Eigen::Matrix4d& clip_from_world,
                 const Eigen::Isometry3d& cam_from_world, const Eigen::Isometry3d& world_from_object) {
    const Mat4f clip = ToGl(clip_from_world * world_from_object.matrix());
    const Eigen::Isometry3d cam_from_object = cam_from_world * world_from_object;
    const Mat4f cam = ToGl(cam_from_object.matrix());
    const Mat4f world_m = ToGl(world_from_object.matrix());
    const Eigen::Matrix3f cam_normal = cam_from_object.linear().inverse().transpose().cast<float>();
    const Eigen::Matrix3f world_normal = world_from_object.linear().inverse().transpose().cast<float>();
    glUniformMatrix4fv(su.clip_from_object, 1, GL_FALSE, clip.m);
    glUniformMatrix4fv(su.cam_from_object, 1, GL_FALSE, cam.m);
    glUniformMatrix3fv(su.cam_normal_from_object, 1, GL_FALSE, cam_normal.data());
    glUniformMatrix4fv(su.world_from_object, 1, GL_FALSE, world_m.m);
    glUniformMatrix3fv(su.world_normal_from_object, 1, GL_FALSE, world_normal.data());
    glUniform1ui(su.id, id);
    for (const GpuPrimitive& p : model.primitives) {
      glUniform4fv(su.base_color, 1, p.material.base_color);
      glUniform1i(su.unlit, p.material.unlit ? 1 : 0);
      const bool textured = p.texture >= 0 && p.texture < static_cast<int>(model.textures.size());
      glUniform1i(su.has_texture, textured ? 1 : 0);
      if (textured) glBindTextureUnit(0, model.textures[p.texture].get());
      glBindVertexArray(p.vao.get());
      glDrawArrays(GL_TRIANGLES, 0, p.count);
    }
  }

  void DrawWorld(const Eigen::Matrix4d& clip_from_world, const Eigen::Isometry3d& cam_from_world, double t,
                 bool with_objects) {
    DrawModel(ground, kGroundId, clip_from_world, cam_from_world, Eigen::Isometry3d::Identity());
    if (!with_objects) return;
    for (size_t i = 0; i < objects.size(); ++i) {
      DrawModel(objects[i], static_cast<uint16_t>(world.objects[i].id), clip_from_world, cam_from_world,
                world.objects[i].WorldFromObjectAt(t));
    }
  }

  void ClearTarget(bool with_plane) {
    const float sky[4] = {static_cast<float>(options.sky_rgb[0]), static_cast<float>(options.sky_rgb[1]),
                          static_cast<float>(options.sky_rgb[2]), 1.f};
    const float zero[4] = {0, 0, 0, 0};
    const GLuint none[4] = {kSkyId, 0, 0, 0};
    const float one = 1.f;
    glClearBufferfv(GL_COLOR, 0, sky);
    if (with_plane) glClearBufferfv(GL_COLOR, 1, zero);
    glClearBufferuiv(GL_COLOR, 2, none);
    glClearBufferfv(GL_DEPTH, 0, &one);
  }

  CameraImages RenderCamera(CameraId id, const Eigen::Isometry3d& world_from_vehicle, double t) {
    context.MakeCurrent();
    CameraTarget& c = cameras[Index(id)];
    const Eigen::Isometry3d world_from_cam = world_from_vehicle * rig.camera(id).vehicle_from_camera;
    const Eigen::Isometry3d cam_from_world = world_from_cam.inverse();
    UpdateShadows(world_from_vehicle, t, true);

    glUseProgram(scene_program.get());
    glUniform1i(su.texture, 0);
    BindShadows();
    const Eigen::Vector3d eye = world_from_cam.translation();
    SetLighting(Eigen::Vector4d(eye.x(), eye.y(), eye.z(), 1.0));
    glBindFramebuffer(GL_FRAMEBUFFER, face_fbo.get());
    glEnable(GL_DEPTH_TEST);
    glDepthFunc(GL_LESS);
    glDisable(GL_CULL_FACE);
    glEnable(GL_SCISSOR_TEST);
    for (int f = 0; f < 6; ++f) {
      const auto& sc = c.scissor[f];
      if (sc[2] == 0) continue;
      glViewport(TileOrigin(f).x(), TileOrigin(f).y(), face_size, face_size);
      glScissor(sc[0], sc[1], sc[2], sc[3]);
      ClearTarget(true);
      // The face's 90-degree frustum widened by the guard band on every side.
      const Eigen::Matrix4d proj =
          FromGlm(glm::frustum(-extent * kNear, extent * kNear, -extent * kNear, extent * kNear, kNear, kFar));
      const Eigen::Matrix4d clip_from_world = proj * FaceView(f) * cam_from_world.matrix();
      DrawWorld(clip_from_world, cam_from_world, t, true);
      if (has_ego) DrawModel(ego, kEgoId, clip_from_world, cam_from_world, world_from_vehicle * world.vehicle_from_ego_body);
    }
    glDisable(GL_SCISSOR_TEST);
    glGenerateTextureMipmap(face_color.get());

    glBindFramebuffer(GL_FRAMEBUFFER, c.fbo.get());
    glViewport(0, 0, c.width, c.height);
    glDisable(GL_DEPTH_TEST);
    glUseProgram(lookup_program.get());
    const GLuint lp = lookup_program.get();
    glUniform1i(glGetUniformLocation(lp, "u_rays"), 0);
    glUniform1i(glGetUniformLocation(lp, "u_lut"), 1);
    glUniform1i(glGetUniformLocation(lp, "u_color"), 2);
    glUniform1i(glGetUniformLocation(lp, "u_plane"), 3);
    glUniform1i(glGetUniformLocation(lp, "u_id"), 4);
    glBindTextureUnit(0, c.rays.get());
    glBindTextureUnit(1, c.lut.get());
    glBindTextureUnit(2, face_color.get());
    glBindTextureUnit(3, face_plane.get());
    glBindTextureUnit(4, face_id.get());
    glBindVertexArray(empty_vao.get());
    glDrawArrays(GL_TRIANGLES, 0, 3);

    CameraImages out;
    out.bgr.create(c.height, c.width, CV_8UC3);
    out.distance_m.create(c.height, c.width, CV_32F);
    out.instance_id.create(c.height, c.width, CV_16U);
    glPixelStorei(GL_PACK_ALIGNMENT, 1);
    glGetTextureImage(c.color.get(), 0, GL_BGR, GL_UNSIGNED_BYTE, static_cast<GLsizei>(out.bgr.total() * 3), out.bgr.data);
    glGetTextureImage(c.distance.get(), 0, GL_RED, GL_FLOAT, static_cast<GLsizei>(out.distance_m.total() * 4),
                      out.distance_m.data);
    glGetTextureImage(c.id.get(), 0, GL_RED_INTEGER, GL_UNSIGNED_SHORT, static_cast<GLsizei>(out.instance_id.total() * 2),
                      out.instance_id.data);
    CheckGl("Renderer::RenderCamera");
    return out;
  }

  TopViewTarget& TopViewFor(int w, int h) {
    auto it = topviews.find({w, h});
    if (it != topviews.end()) return it->second;
    TopViewTarget t;
    t.color = MakeTexture(GL_TEXTURE_2D);
    glTextureStorage2D(t.color.get(), 1, GL_RGBA8, w, h);
    t.id = MakeTexture(GL_TEXTURE_2D);
    glTextureStorage2D(t.id.get(), 1, GL_R16UI, w, h);
    t.depth = MakeRenderbuffer();
    glNamedRenderbufferStorage(t.depth.get(), GL_DEPTH_COMPONENT32F, w, h);
    t.fbo = MakeFramebuffer();
    glNamedFramebufferTexture(t.fbo.get(), GL_COLOR_ATTACHMENT0, t.color.get(), 0);
    glNamedFramebufferTexture(t.fbo.get(), GL_COLOR_ATTACHMENT2, t.id.get(), 0);
    glNamedFramebufferRenderbuffer(t.fbo.get(), GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, t.depth.get());
    const GLenum bufs[3] = {GL_COLOR_ATTACHMENT0, GL_NONE, GL_COLOR_ATTACHMENT2};
    glNamedFramebufferDrawBuffers(t.fbo.get(), 3, bufs);
    return topviews.emplace(std::make_pair(w, h), std::move(t)).first->second;
  }

  TopView RenderTopView(const BevGeometry& bev, const Eigen::Isometry3d& world_from_vehicle, double t,
                        bool with_objects, bool ego_shadow) {
    bev.Check();
    context.MakeCurrent();
    const int w = bev.width_px(), h = bev.height_px();
    TopViewTarget& target = TopViewFor(w, h);
    // The vehicle's ground frame: its planar pose (x, y, yaw) on z = 0.
    const Eigen::Isometry3d ground_from_world = PlanarPart(world_from_vehicle).inverse();
    // Ground frame -> NDC: image column u grows to the right (-y), framebuffer row
    // v grows with image row (towards -x); depth falls with height.
    constexpr double kZTop = 30.0, kZBottom = -1.0;
    Eigen::Matrix4d ndc_from_ground = Eigen::Matrix4d::Zero();
    ndc_from_ground(0, 1) = -2.0 / (w * bev.m_per_px);
    ndc_from_ground(0, 3) = 2.0 * bev.y_max_m / (w * bev.m_per_px) - 1.0;
    ndc_from_ground(1, 0) = -2.0 / (h * bev.m_per_px);
    ndc_from_ground(1, 3) = 2.0 * bev.x_max_m / (h * bev.m_per_px) - 1.0;
    ndc_from_ground(2, 2) = -2.0 / (kZTop - kZBottom);
    ndc_from_ground(2, 3) = (kZTop + kZBottom) / (kZTop - kZBottom);
    ndc_from_ground(3, 3) = 1.0;

    UpdateShadows(world_from_vehicle, t, ego_shadow);
    glUseProgram(scene_program.get());
    glUniform1i(su.texture, 0);
    BindShadows();
    SetLighting(Eigen::Vector4d(0, 0, 1, 0));
    glBindFramebuffer(GL_FRAMEBUFFER, target.fbo.get());
    glViewport(0, 0, w, h);
    glEnable(GL_DEPTH_TEST);
    glDepthFunc(GL_LESS);
    glDisable(GL_CULL_FACE);
    ClearTarget(false);
    DrawWorld(ndc_from_ground * ground_from_world.matrix(), ground_from_world, t, with_objects);

    TopView out;
    out.bgr.create(h, w, CV_8UC3);
    out.instance_id.create(h, w, CV_16U);
    glPixelStorei(GL_PACK_ALIGNMENT, 1);
    glGetTextureImage(target.color.get(), 0, GL_BGR, GL_UNSIGNED_BYTE, static_cast<GLsizei>(out.bgr.total() * 3),
                      out.bgr.data);
    glGetTextureImage(target.id.get(), 0, GL_RED_INTEGER, GL_UNSIGNED_SHORT,
                      static_cast<GLsizei>(out.instance_id.total() * 2), out.instance_id.data);
    CheckGl("Renderer::RenderTopView");
    return out;
  }
};

Renderer::Renderer(GlContext& context, const World& world, const Rig& rig, const LightingSpec& lighting,
                   const RendererOptions& options)
    : impl_(std::make_unique<Impl>(context, world, rig, lighting, options)) {}
Renderer::~Renderer() = default;

CameraImages Renderer::RenderCamera(CameraId camera, const Eigen::Isometry3d& world_from_vehicle, double t) {
  return impl_->RenderCamera(camera, world_from_vehicle, t);
}

std::array<CameraImages, 4> Renderer::RenderRig(const Eigen::Isometry3d& world_from_vehicle, double t) {
  std::array<CameraImages, 4> out;
  for (CameraId id : kAllCameras) out[Index(id)] = RenderCamera(id, world_from_vehicle, t);
  return out;
}

TopView Renderer::RenderTopView(const BevGeometry& bev, const Eigen::Isometry3d& world_from_vehicle, double t,
                                bool with_objects, bool ego_shadow) {
  return impl_->RenderTopView(bev, world_from_vehicle, t, with_objects, ego_shadow);
}

int Renderer::cube_face_px() const { return impl_->face_px; }

}  // namespace avm::sim
