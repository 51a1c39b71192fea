#pragma once
// GLSL sources of the renderer.

namespace avm::sim::shaders {

// Scene pass: lit, textured triangles; also writes each texel's exact surface
// plane in the camera frame (n, d with n.p = d) and the instance id.
inline constexpr const char* kSceneVertex = R"(#version 450 core
layout(location = 0) in vec3 a_position;
layout(location = 1) in vec3 a_normal;
layout(location = 2) in vec2 a_uv;
layout(location = 3) in vec3 a_face_normal;
uniform mat4 u_clip_from_object;
uniform mat4 u_cam_from_object;
uniform mat3 u_cam_normal_from_object;
uniform mat4 u_world_from_object;
uniform mat3 u_world_normal_from_object;
out vec3 v_position_world;
out vec3 v_normal_world;
out vec2 v_uv;
flat out vec4 v_plane;
void main() {
  vec3 p_cam = (u_cam_from_object * vec4(a_position, 1.0)).xyz;
  vec3 n_cam = normalize(u_cam_normal_from_object * a_face_normal);
  v_plane = vec4(n_cam, dot(n_cam, p_cam));
  v_position_world = (u_world_from_object * vec4(a_position, 1.0)).xyz;
  v_normal_world = u_world_normal_from_object * a_normal;
  v_uv = a_uv;
  gl_Position = u_clip_from_object * vec4(a_position, 1.0);
}
)";

inline constexpr const char* kSceneFragment = R"(#version 450 core
in vec3 v_position_world;
in vec3 v_normal_world;
in vec2 v_uv;
flat in vec4 v_plane;
uniform vec4 u_base_color;
uniform bool u_has_texture;
uniform sampler2D u_texture;
uniform bool u_unlit;
uniform vec3 u_sun_world;    // unit vector towards the sun
uniform float u_sun_strength;
uniform float u_ambient;
uniform vec4 u_eye_world;    // w = 1: eye point; w = 0: direction towards the eye
uniform uint u_id;
uniform bool u_shadows;
uniform mat4 u_light_from_world;     // world -> shadow map texture space [0, 1]^3
uniform sampler2DShadow u_shadow_map;
layout(location = 0) out vec4 o_color;
layout(location = 1) out vec4 o_plane;
layout(location = 2) out uint o_id;
void main() {
  vec4 c = u_base_color;
  if (u_has_texture) c *= texture(u_texture, v_uv);
  if (!u_unlit) {
    vec3 n = normalize(v_normal_world);
    vec3 to_eye = u_eye_world.w > 0.5 ? u_eye_world.xyz - v_position_world : u_eye_world.xyz;
    if (dot(n, to_eye) < 0.0) n = -n;  // two-sided: light the side we see
    float sun = max(dot(n, u_sun_world), 0.0);
    if (u_shadows && sun > 0.0) {
      vec4 l = u_light_from_world * vec4(v_position_world, 1.0);
      if (all(greaterThan(l.xyz, vec3(0.0))) && all(lessThan(l.xyz, vec3(1.0)))) {
        sun *= texture(u_shadow_map, vec3(l.xy, l.z - 0.0005));  // 2 x 2 percentage-closer filtering
      }
    }
    c.rgb *= u_ambient + u_sun_strength * sun;
  }
  o_color = vec4(clamp(c.rgb, 0.0, 1.0), 1.0);
  o_plane = v_plane;
  o_id = u_id;
}
)";

// Shadow pass: depth only, seen from the sun.
inline constexpr const char* kDepthVertex = R"(#version 450 core
layout(location = 0) in vec3 a_position;
uniform mat4 u_clip_from_object;
void main() { gl_Position = u_clip_from_object * vec4(a_position, 1.0); }
)";
inline constexpr const char* kDepthFragment = R"(#version 450 core
void main() {}
)";

// Lookup pass: every output pixel fetches its ray and samples the cube along it.
inline constexpr const char* kLookupVertex = R"(#version 450 core
void main() {
  vec2 p = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);
  gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
)";

// The six faces are tiles of one atlas, each a 90-degree view along a cube axis
// widened by a guard band; the lookup table names every pixel's atlas position
// and mip level (implicit derivatives would jump at face seams).
inline constexpr const char* kLookupFragment = R"(#version 450 core
uniform sampler2D u_rays;   // xyz: unit ray in the camera frame, w: 1 inside the lens
uniform sampler2D u_lut;    // face, atlas s, atlas t, mip level
uniform sampler2D u_color;  // colour atlas, mipmapped
uniform sampler2D u_plane;  // surface planes (n, d) in the camera frame
uniform usampler2D u_id;    // instance ids
layout(location = 0) out vec4 o_color;
layout(location = 1) out float o_distance;
layout(location = 2) out uint o_id;
void main() {
  // Image row r is framebuffer row r, so reading the texture back gives rows top-down.
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec4 ray = texelFetch(u_rays, p, 0);
  vec4 entry = texelFetch(u_lut, p, 0);
  vec4 c = textureLod(u_color, entry.yz, entry.w);
  // Truth is point-sampled: the exact plane of the nearest texel's surface, cut
  // by this pixel's own ray.
  ivec2 size = textureSize(u_plane, 0);
  ivec2 texel = clamp(ivec2(entry.yz * vec2(size)), ivec2(0), size - 1);
  vec4 plane = texelFetch(u_plane, texel, 0);
  uint id = texelFetch(u_id, texel, 0).r;
  float denom = dot(plane.xyz, ray.xyz);
  float t = abs(denom) > 1e-12 ? plane.w / denom : 0.0;
  bool inside = ray.w > 0.5;
  o_color = inside ? vec4(c.rgb, 1.0) : vec4(0.0, 0.0, 0.0, 1.0);
  o_distance = (inside && t > 0.0) ? t : 0.0;
  o_id = inside ? id : 65535u;
}
)";

}  // namespace avm::sim::shaders
