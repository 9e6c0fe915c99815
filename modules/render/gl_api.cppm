// lagrain.render:gl_api — OSMesa and the GL entry points the renderer calls, loaded at the first
// frame: dlopen of libOSMesa, then OSMesaGetProcAddress for each. The binary does not link
// libOSMesa, so a run that renders nothing never loads it nor the LLVM it pulls in (docs/performance.md).
module;
#define GL_GLEXT_PROTOTYPES  // the prototypes give each pointer its type; none is called directly
#include <GL/gl.h>
#include <GL/glext.h>
#include <GL/osmesa.h>
#include <dlfcn.h>
#include <stdexcept>
#include <string>
#define LAGRAIN_GL(X)                                                                                               \
  X(AttachShader) X(BindBuffer) X(BindVertexArray) X(BlendFunc) X(BufferData) X(Clear) X(ClearColor)               \
  X(CompileShader) X(CreateProgram) X(CreateShader) X(DeleteBuffers) X(DeleteProgram) X(DeleteShader)              \
  X(DeleteVertexArrays) X(Disable) X(DrawArraysInstanced) X(Enable) X(EnableVertexAttribArray) X(Finish)           \
  X(GenBuffers) X(GenVertexArrays) X(GetError) X(GetProgramInfoLog) X(GetProgramiv) X(GetShaderInfoLog)            \
  X(GetShaderiv) X(GetUniformLocation) X(LinkProgram) X(Scissor) X(ShaderSource) X(Uniform1f) X(Uniform2f)         \
  X(Uniform3f) X(UseProgram) X(VertexAttribDivisor) X(VertexAttribPointer) X(Viewport)
#define LAGRAIN_OSMESA(X) X(CreateContextAttribs) X(DestroyContext) X(MakeCurrent) X(GetProcAddress)
module lagrain.render:gl_api;

namespace lagrain::render {

// glX is X here, OSMesaX is X too (the names do not overlap).
struct GlApi {
#define LAGRAIN_GL_POINTER(f) decltype(&::gl##f) f = nullptr;
#define LAGRAIN_OSMESA_POINTER(f) decltype(&::OSMesa##f) f = nullptr;
  LAGRAIN_GL(LAGRAIN_GL_POINTER)
  LAGRAIN_OSMESA(LAGRAIN_OSMESA_POINTER)
#undef LAGRAIN_GL_POINTER
#undef LAGRAIN_OSMESA_POINTER
};

// The table, loaded on the first call (throws, naming the library and what it lacks, when it cannot be).
inline const GlApi& gl() {
  static const GlApi api = [] {
    GlApi a;
    void* lib = dlopen("libOSMesa.so.8", RTLD_NOW | RTLD_LOCAL);
    if (!lib) lib = dlopen("libOSMesa.so", RTLD_NOW | RTLD_LOCAL);
    if (!lib) throw std::runtime_error(std::string("Renderer: cannot load libOSMesa.so.8: ") + dlerror());
    std::string missing;
#define LAGRAIN_OSMESA_SYMBOL(f)                                              \
  a.f = reinterpret_cast<decltype(a.f)>(dlsym(lib, "OSMesa" #f));           \
  if (!a.f) missing += " OSMesa" #f;
    LAGRAIN_OSMESA(LAGRAIN_OSMESA_SYMBOL)
#undef LAGRAIN_OSMESA_SYMBOL
    if (!missing.empty()) throw std::runtime_error("Renderer: libOSMesa.so.8 lacks" + missing);
#define LAGRAIN_GL_SYMBOL(f)                                                  \
  a.f = reinterpret_cast<decltype(a.f)>(a.GetProcAddress("gl" #f));         \
  if (!a.f) a.f = reinterpret_cast<decltype(a.f)>(dlsym(lib, "gl" #f));     \
  if (!a.f) missing += " gl" #f;
    LAGRAIN_GL(LAGRAIN_GL_SYMBOL)
#undef LAGRAIN_GL_SYMBOL
    if (!missing.empty()) throw std::runtime_error("Renderer: libOSMesa.so.8 lacks" + missing);
    return a;
  }();
  return api;
}

}  // namespace lagrain::render
