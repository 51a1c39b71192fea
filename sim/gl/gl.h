#pragma once
// The GL API of the renderer. GL 1.x entry points link directly (every GL
// library exports them); everything newer is resolved at run time through the
// context's GetProcAddress (OSMesa exports no GL 4.5 DSA symbols; EGL works the
// same way), into one process-wide table loaded by LoadGlFunctions.
#include <GL/gl.h>
#include <GL/glext.h>

// X(PFN type, name) for every post-1.1 function the renderer uses.
#define AVM_GL_FUNCTIONS(X) \
  X(PFNGLATTACHSHADERPROC, glAttachShader) \
  X(PFNGLBINDFRAMEBUFFERPROC, glBindFramebuffer) \
  X(PFNGLBINDTEXTUREUNITPROC, glBindTextureUnit) \
  X(PFNGLBINDVERTEXARRAYPROC, glBindVertexArray) \
  X(PFNGLCHECKFRAMEBUFFERSTATUSPROC, glCheckFramebufferStatus) \
  X(PFNGLCLEARBUFFERFVPROC, glClearBufferfv) \
  X(PFNGLCLEARBUFFERUIVPROC, glClearBufferuiv) \
  X(PFNGLCOMPILESHADERPROC, glCompileShader) \
  X(PFNGLCREATEBUFFERSPROC, glCreateBuffers) \
  X(PFNGLCREATEFRAMEBUFFERSPROC, glCreateFramebuffers) \
  X(PFNGLCREATEPROGRAMPROC, glCreateProgram) \
  X(PFNGLCREATERENDERBUFFERSPROC, glCreateRenderbuffers) \
  X(PFNGLCREATESHADERPROC, glCreateShader) \
  X(PFNGLCREATETEXTURESPROC, glCreateTextures) \
  X(PFNGLCREATEVERTEXARRAYSPROC, glCreateVertexArrays) \
  X(PFNGLDELETEBUFFERSPROC, glDeleteBuffers) \
  X(PFNGLDELETEFRAMEBUFFERSPROC, glDeleteFramebuffers) \
  X(PFNGLDELETEPROGRAMPROC, glDeleteProgram) \
  X(PFNGLDELETERENDERBUFFERSPROC, glDeleteRenderbuffers) \
  X(PFNGLDELETESHADERPROC, glDeleteShader) \
  X(PFNGLDELETEVERTEXARRAYSPROC, glDeleteVertexArrays) \
  X(PFNGLENABLEVERTEXARRAYATTRIBPROC, glEnableVertexArrayAttrib) \
  X(PFNGLGENERATETEXTUREMIPMAPPROC, glGenerateTextureMipmap) \
  X(PFNGLGETPROGRAMINFOLOGPROC, glGetProgramInfoLog) \
  X(PFNGLGETPROGRAMIVPROC, glGetProgramiv) \
  X(PFNGLGETSHADERINFOLOGPROC, glGetShaderInfoLog) \
  X(PFNGLGETSHADERIVPROC, glGetShaderiv) \
  X(PFNGLGETTEXTUREIMAGEPROC, glGetTextureImage) \
  X(PFNGLGETUNIFORMLOCATIONPROC, glGetUniformLocation) \
  X(PFNGLLINKPROGRAMPROC, glLinkProgram) \
  X(PFNGLNAMEDBUFFERSTORAGEPROC, glNamedBufferStorage) \
  X(PFNGLNAMEDFRAMEBUFFERDRAWBUFFERPROC, glNamedFramebufferDrawBuffer) \
  X(PFNGLNAMEDFRAMEBUFFERDRAWBUFFERSPROC, glNamedFramebufferDrawBuffers) \
  X(PFNGLNAMEDFRAMEBUFFERRENDERBUFFERPROC, glNamedFramebufferRenderbuffer) \
  X(PFNGLNAMEDFRAMEBUFFERTEXTUREPROC, glNamedFramebufferTexture) \
  X(PFNGLNAMEDRENDERBUFFERSTORAGEPROC, glNamedRenderbufferStorage) \
  X(PFNGLSHADERSOURCEPROC, glShaderSource) \
  X(PFNGLTEXTUREPARAMETERFPROC, glTextureParameterf) \
  X(PFNGLTEXTUREPARAMETERIPROC, glTextureParameteri) \
  X(PFNGLTEXTURESTORAGE2DPROC, glTextureStorage2D) \
  X(PFNGLTEXTURESUBIMAGE2DPROC, glTextureSubImage2D) \
  X(PFNGLUNIFORM1FPROC, glUniform1f) \
  X(PFNGLUNIFORM1IPROC, glUniform1i) \
  X(PFNGLUNIFORM1UIPROC, glUniform1ui) \
  X(PFNGLUNIFORM3FPROC, glUniform3f) \
  X(PFNGLUNIFORM4FPROC, glUniform4f) \
  X(PFNGLUNIFORM4FVPROC, glUniform4fv) \
  X(PFNGLUNIFORMMATRIX3FVPROC, glUniformMatrix3fv) \
  X(PFNGLUNIFORMMATRIX4FVPROC, glUniformMatrix4fv) \
  X(PFNGLUSEPROGRAMPROC, glUseProgram) \
  X(PFNGLVERTEXARRAYATTRIBBINDINGPROC, glVertexArrayAttribBinding) \
  X(PFNGLVERTEXARRAYATTRIBFORMATPROC, glVertexArrayAttribFormat) \
  X(PFNGLVERTEXARRAYVERTEXBUFFERPROC, glVertexArrayVertexBuffer) \

#define AVM_GL_DECLARE(type, name) extern type avm_##name;
AVM_GL_FUNCTIONS(AVM_GL_DECLARE)
#undef AVM_GL_DECLARE

#define glAttachShader avm_glAttachShader
#define glBindFramebuffer avm_glBindFramebuffer
#define glBindTextureUnit avm_glBindTextureUnit
#define glBindVertexArray avm_glBindVertexArray
#define glCheckFramebufferStatus avm_glCheckFramebufferStatus
#define glClearBufferfv avm_glClearBufferfv
#define glClearBufferuiv avm_glClearBufferuiv
#define glCompileShader avm_glCompileShader
#define glCreateBuffers avm_glCreateBuffers
#define glCreateFramebuffers avm_glCreateFramebuffers
#define glCreateProgram avm_glCreateProgram
#define glCreateRenderbuffers avm_glCreateRenderbuffers
#define glCreateShader avm_glCreateShader
#define glCreateTextures avm_glCreateTextures
#define glCreateVertexArrays avm_glCreateVertexArrays
#define glDeleteBuffers avm_glDeleteBuffers
#define glDeleteFramebuffers avm_glDeleteFramebuffers
#define glDeleteProgram avm_glDeleteProgram
#define glDeleteRenderbuffers avm_glDeleteRenderbuffers
#define glDeleteShader avm_glDeleteShader
#define glDeleteVertexArrays avm_glDeleteVertexArrays
#define glEnableVertexArrayAttrib avm_glEnableVertexArrayAttrib
#define glGenerateTextureMipmap avm_glGenerateTextureMipmap
#define glGetProgramInfoLog avm_glGetProgramInfoLog
#define glGetProgramiv avm_glGetProgramiv
#define glGetShaderInfoLog avm_glGetShaderInfoLog
#define glGetShaderiv avm_glGetShaderiv
#define glGetTextureImage avm_glGetTextureImage
#define glGetUniformLocation avm_glGetUniformLocation
#define glLinkProgram avm_glLinkProgram
#define glNamedBufferStorage avm_glNamedBufferStorage
#define glNamedFramebufferDrawBuffer avm_glNamedFramebufferDrawBuffer
#define glNamedFramebufferDrawBuffers avm_glNamedFramebufferDrawBuffers
#define glNamedFramebufferRenderbuffer avm_glNamedFramebufferRenderbuffer
#define glNamedFramebufferTexture avm_glNamedFramebufferTexture
#define glNamedRenderbufferStorage avm_glNamedRenderbufferStorage
#define glShaderSource avm_glShaderSource
#define glTextureParameterf avm_glTextureParameterf
#define glTextureParameteri avm_glTextureParameteri
#define glTextureStorage2D avm_glTextureStorage2D
#define glTextureSubImage2D avm_glTextureSubImage2D
#define glUniform1f avm_glUniform1f
#define glUniform1i avm_glUniform1i
#define glUniform1ui avm_glUniform1ui
#define glUniform3f avm_glUniform3f
#define glUniform4f avm_glUniform4f
#define glUniform4fv avm_glUniform4fv
#define glUniformMatrix3fv avm_glUniformMatrix3fv
#define glUniformMatrix4fv avm_glUniformMatrix4fv
#define glUseProgram avm_glUseProgram
#define glVertexArrayAttribBinding avm_glVertexArrayAttribBinding
#define glVertexArrayAttribFormat avm_glVertexArrayAttribFormat
#define glVertexArrayVertexBuffer avm_glVertexArrayVertexBuffer

namespace avm::sim {
// Resolves every function of AVM_GL_FUNCTIONS through `get_proc`; throws
// std::runtime_error naming the first one the driver does not provide.
using GlProcLoader = void* (*)(const char* name);
void LoadGlFunctions(GlProcLoader get_proc);
}  // namespace avm::sim
