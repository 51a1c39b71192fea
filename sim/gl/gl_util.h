#pragma once
// Small RAII owners for GL objects and shader compilation.

#include <string>
#include <utility>

#include "sim/gl/gl.h"

namespace avm::sim {

// Owns one GL object name; Deleter is a function like glDeleteTextures(1, &id).
template <void (*Delete)(GLuint)>
class GlObject {
 public:
  GlObject() = default;
  explicit GlObject(GLuint id) : id_(id) {}
  ~GlObject() { Reset(); }
  GlObject(GlObject&& o) noexcept : id_(std::exchange(o.id_, 0)) {}
  GlObject& operator=(GlObject&& o) noexcept {
    if (this != &o) {
      Reset();
      id_ = std::exchange(o.id_, 0);
    }
    return *this;
  }
  GlObject(const GlObject&) = delete;
  GlObject& operator=(const GlObject&) = delete;
  GLuint get() const { return id_; }
  void Reset() {
    if (id_ != 0) Delete(id_);
    id_ = 0;
  }

 private:
  GLuint id_ = 0;
};

void DeleteTexture(GLuint id);
void DeleteBuffer(GLuint id);
void DeleteVertexArray(GLuint id);
void DeleteFramebuffer(GLuint id);
void DeleteRenderbuffer(GLuint id);
void DeleteProgram(GLuint id);

using GlTexture = GlObject<DeleteTexture>;
using GlBuffer = GlObject<DeleteBuffer>;
using GlVertexArray = GlObject<DeleteVertexArray>;
using GlFramebuffer = GlObject<DeleteFramebuffer>;
using GlRenderbuffer = GlObject<DeleteRenderbuffer>;
using GlProgram = GlObject<DeleteProgram>;

GlTexture MakeTexture(GLenum target);
GlBuffer MakeBuffer();
GlVertexArray MakeVertexArray();
GlFramebuffer MakeFramebuffer();
GlRenderbuffer MakeRenderbuffer();

// Compiles and links a vertex + fragment program; throws std::runtime_error with
// the driver's log and `name` on failure.
GlProgram CompileProgram(const std::string& name, const std::string& vertex_source,
                         const std::string& fragment_source);

// Throws std::runtime_error naming `where` if glGetError reports an error.
void CheckGl(const char* where);
// Throws if the bound draw framebuffer is incomplete.
void CheckFramebuffer(const char* where);

}  // namespace avm::sim
