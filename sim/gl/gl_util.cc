#include "sim/gl/gl_util.h"

#include <stdexcept>
#include <vector>

namespace avm::sim {

void DeleteTexture(GLuint id) { glDeleteTextures(1, &id); }
void DeleteBuffer(GLuint id) { glDeleteBuffers(1, &id); }
void DeleteVertexArray(GLuint id) { glDeleteVertexArrays(1, &id); }
void DeleteFramebuffer(GLuint id) { glDeleteFramebuffers(1, &id); }
void DeleteRenderbuffer(GLuint id) { glDeleteRenderbuffers(1, &id); }
void DeleteProgram(GLuint id) { glDeleteProgram(id); }

GlTexture MakeTexture(GLenum target) {
  GLuint id = 0;
  glCreateTextures(target, 1, &id);
  return GlTexture(id);
}
GlBuffer MakeBuffer() {
  GLuint id = 0;
  glCreateBuffers(1, &id);
  return GlBuffer(id);
}
GlVertexArray MakeVertexArray() {
  GLuint id = 0;
  glCreateVertexArrays(1, &id);
  return GlVertexArray(id);
}
GlFramebuffer MakeFramebuffer() {
  GLuint id = 0;
  glCreateFramebuffers(1, &id);
  return GlFramebuffer(id);
}
GlRenderbuffer MakeRenderbuffer() {
  GLuint id = 0;
  glCreateRenderbuffers(1, &id);
  return GlRenderbuffer(id);
}

namespace {

GLuint CompileStage(const std::string& name, GLenum stage, const std::string& source) {
  const GLuint shader = glCreateShader(stage);
  const char* text = source.c_str();
  glShaderSource(shader, 1, &text, nullptr);
  glCompileShader(shader);
  GLint ok = 0;
  glGetShaderiv(shader, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    GLint length = 0;
    glGetShaderiv(shader, GL_INFO_LOG_LENGTH, &length);
    std::vector<char> log(static_cast<size_t>(length) + 1);
    glGetShaderInfoLog(shader, length, nullptr, log.data());
    glDeleteShader(shader);
    throw std::runtime_error("shader '" + name + "' (" +
                             (stage == GL_VERTEX_SHADER ? "vertex" : "fragment") +
                             ") does not compile: " + log.data());
  }
  return shader;
}

}  // namespace

GlProgram CompileProgram(const std::string& name, const std::string& vs, const std::string& fs) {
  const GLuint v = CompileStage(name, GL_VERTEX_SHADER, vs);
  const GLuint f = CompileStage(name, GL_FRAGMENT_SHADER, fs);
  GlProgram program(glCreateProgram());
  glAttachShader(program.get(), v);
  glAttachShader(program.get(), f);
  glLinkProgram(program.get());
  glDeleteShader(v);
  glDeleteShader(f);
  GLint ok = 0;
  glGetProgramiv(program.get(), GL_LINK_STATUS, &ok);
  if (!ok) {
    GLint length = 0;
    glGetProgramiv(program.get(), GL_INFO_LOG_LENGTH, &length);
    std::vector<char> log(static_cast<size_t>(length) + 1);
    glGetProgramInfoLog(program.get(), length, nullptr, log.data());
    throw std::runtime_error("shader program '" + name + "' does not link: " + log.data());
  }
  return program;
}

void CheckGl(const char* where) {
  const GLenum error = glGetError();
  if (error != GL_NO_ERROR) {
    throw std::runtime_error(std::string("GL error 0x") + std::to_string(error) + " in " + where);
  }
}

void CheckFramebuffer(const char* where) {
  const GLenum status = glCheckFramebufferStatus(GL_DRAW_FRAMEBUFFER);
  if (status != GL_FRAMEBUFFER_COMPLETE) {
    throw std::runtime_error(std::string("framebuffer incomplete (0x") + std::to_string(status) +
                             ") in " + where);
  }
}

}  // namespace avm::sim
