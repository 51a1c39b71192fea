#pragma once
// An off-screen GL 4.5 core context behind a small interface, so that surfaceless
// EGL can replace OSMesa (removed from Mesa 25.1) without touching the renderer.

#include <memory>
#include <string>

namespace avm::sim {

class GlContext {
 public:
  virtual ~GlContext() = default;
  // Binds the context to the calling thread.
  virtual void MakeCurrent() = 0;
  // "4.5 (Core Profile) Mesa ... | llvmpipe ..." for logs and reports.
  virtual std::string Describe() const = 0;
};

// Creates a GL 4.5 core-profile OSMesa context; throws std::runtime_error when the
// driver cannot provide one. Rendering goes to framebuffer objects; the context's
// own buffer is a 1x1 dummy.
std::unique_ptr<GlContext> CreateOsMesaContext();

}  // namespace avm::sim
