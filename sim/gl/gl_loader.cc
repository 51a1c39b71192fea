#include <stdexcept>
#include <string>

#include "sim/gl/gl.h"

#define AVM_GL_DEFINE(type, name) type avm_##name = nullptr;
AVM_GL_FUNCTIONS(AVM_GL_DEFINE)
#undef AVM_GL_DEFINE

namespace avm::sim {

void LoadGlFunctions(GlProcLoader get_proc) {
#define AVM_GL_LOAD(type, name)                                                            \
  avm_##name = reinterpret_cast<type>(get_proc(#name));                                   \
  if (avm_##name == nullptr) throw std::runtime_error("GL driver lacks " #name " (GL 4.5 needed)");
  AVM_GL_FUNCTIONS(AVM_GL_LOAD)
#undef AVM_GL_LOAD
}

}  // namespace avm::sim
