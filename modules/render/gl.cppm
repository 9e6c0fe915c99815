// lagrain.render:gl — the OSMesa OpenGL 3.3 context (llvmpipe, no display) and its two instanced
// shaders: anti-aliased discs with outline and rotation mark, and round-capped line segments.
module;
#include <GL/gl.h>
#include <GL/glext.h>
#include <GL/osmesa.h>
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>
#include <fmt/format.h>
module lagrain.render:gl;
import lagrain.render;
import :canvas;
import :gl_api;

namespace lagrain::render {


struct DiscInstance {
  float x, y, radius, angle;
  Rgba fill;
};
struct SegmentInstance {
  float x0, y0, x1, y1, half_width;  // half width in pixels, whatever the coordinates
  Rgba color;
};
static_assert(sizeof(DiscInstance) == 20 && sizeof(SegmentInstance) == 24);

// Instance coordinates to GL pixels (origin bottom-left, y up): p * scale + offset.
struct Transform {
  float sx = 1, sy = 1, ox = 0, oy = 0;
};

constexpr const char* kCoverageGlsl = R"(
// Fraction of a pixel inside an edge at signed distance d (positive inside).
float coverage(float d) { return smoothstep(-0.5, 0.5, d); }
// A line of half width hw seen at distance `off` from its axis; thinner than a pixel fades instead.
float line_coverage(float hw, float off) { return hw >= 0.5 ? coverage(hw - off) : 2.0 * hw * coverage(0.5 - off); }
)";

constexpr const char* kDiscVertex = R"(#version 330 core
layout(location = 0) in vec2 corner;
layout(location = 1) in vec4 disc;  // centre x, y, radius, rotation
layout(location = 2) in vec4 fill;
uniform vec2 u_scale, u_offset, u_viewport;
out vec2 v_local;                   // pixels from the centre
flat out float v_radius;
flat out vec2 v_dir;
flat out vec4 v_fill;
void main() {
  v_radius = disc.z * abs(u_scale.x);
  v_local = corner * (v_radius + 1.0);  // one pixel of room for the anti-aliased edge
  v_dir = vec2(cos(disc.w), sin(disc.w));
  v_fill = fill;
  vec2 centre = disc.xy * u_scale + u_offset;
  gl_Position = vec4((centre + v_local) / u_viewport * 2.0 - 1.0, 0.0, 1.0);
}
)";

constexpr const char* kDiscFragment = R"(
in vec2 v_local;
flat in float v_radius;
flat in vec2 v_dir;
flat in vec4 v_fill;
uniform float u_outline_px, u_mark_px;
uniform vec3 u_ink;
out vec4 colour;
void main() {
  float d = length(v_local);
  float alpha = coverage(v_radius - d);
  if (alpha <= 0.0) discard;
  float ink = 0.0;
  float outline = min(u_outline_px, 0.12 * v_radius);  // small discs must not turn all outline
  if (outline > 0.0) ink = min(outline, 1.0) * coverage(d - (v_radius - max(outline, 1.0)));
  float mark = min(u_mark_px, 0.08 * v_radius);
  if (mark > 0.0) {
    float along = clamp(dot(v_local, v_dir), 0.0, v_radius);
    ink = max(ink, line_coverage(mark, length(v_local - v_dir * along)));
  }
  colour = vec4(mix(v_fill.rgb, u_ink, ink), alpha * v_fill.a);
}
)";

constexpr const char* kSegmentVertex = R"(#version 330 core
layout(location = 0) in vec2 corner;
layout(location = 1) in vec4 ends;
layout(location = 2) in float half_width;
layout(location = 3) in vec4 rgba;
uniform vec2 u_scale, u_offset, u_viewport;
out vec2 v_local;  // pixels along the segment from its start, and across it
flat out float v_length, v_half_width;
flat out vec4 v_rgba;
void main() {
  vec2 a = ends.xy * u_scale + u_offset, b = ends.zw * u_scale + u_offset;
  v_length = length(b - a);
  vec2 u = v_length > 0.0 ? (b - a) / v_length : vec2(1.0, 0.0);
  float pad = max(half_width, 0.5) + 1.0;
  v_local = vec2(mix(-pad, v_length + pad, 0.5 * (corner.x + 1.0)), corner.y * pad);
  v_half_width = half_width;
  v_rgba = rgba;
  vec2 p = a + u * v_local.x + vec2(-u.y, u.x) * v_local.y;
  gl_Position = vec4(p / u_viewport * 2.0 - 1.0, 0.0, 1.0);
}
)";

constexpr const char* kSegmentFragment = R"(
in vec2 v_local;
flat in float v_length, v_half_width;
flat in vec4 v_rgba;
out vec4 colour;
void main() {
  float beyond = max(max(-v_local.x, v_local.x - v_length), 0.0);  // round caps
  float a = line_coverage(v_half_width, length(vec2(beyond, v_local.y))) * v_rgba.a;
  if (a <= 0.0) discard;
  colour = vec4(v_rgba.rgb, a);
}
)";

GLuint compile_shader(GLenum type, const std::string& source) {
  const GLuint shader = gl().CreateShader(type);
  const char* text = source.c_str();
  gl().ShaderSource(shader, 1, &text, nullptr);
  gl().CompileShader(shader);
  GLint ok = 0;
  gl().GetShaderiv(shader, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048] = "";
    gl().GetShaderInfoLog(shader, sizeof log, nullptr, log);
    throw std::runtime_error(fmt::format("Renderer: shader does not compile: {}", log));
  }
  return shader;
}

GLuint link_program(const char* vertex, const char* fragment) {
  const GLuint vs = compile_shader(GL_VERTEX_SHADER, vertex);
  const GLuint fs = compile_shader(GL_FRAGMENT_SHADER, std::string("#version 330 core\n") + kCoverageGlsl + fragment);
  const GLuint program = gl().CreateProgram();
  gl().AttachShader(program, vs);
  gl().AttachShader(program, fs);
  gl().LinkProgram(program);
  gl().DeleteShader(vs);
  gl().DeleteShader(fs);
  GLint ok = 0;
  gl().GetProgramiv(program, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[2048] = "";
    gl().GetProgramInfoLog(program, sizeof log, nullptr, log);
    throw std::runtime_error(fmt::format("Renderer: shader program does not link: {}", log));
  }
  return program;
}

// Per-instance attribute `location`: `count` components at `offset` in a struct of `stride` bytes.
void instance_attribute(GLuint location, int count, GLenum type, std::size_t offset, int stride) {
  gl().EnableVertexAttribArray(location);
  gl().VertexAttribPointer(location, count, type, type == GL_UNSIGNED_BYTE ? GL_TRUE : GL_FALSE, stride,
                        reinterpret_cast<const void*>(offset));
  gl().VertexAttribDivisor(location, 1);
}

class GlContext {
 public:
  struct Destroy {
    void operator()(OSMesaContext c) const { gl().DestroyContext(c); }
  };
  using Context = std::unique_ptr<std::remove_pointer_t<OSMesaContext>, Destroy>;
  int width, height;
  Context context;
  std::vector<std::uint8_t> rgba;  // OSMesa's colour buffer, bottom row first
  GLuint disc_program = 0, segment_program = 0;
  GLuint quad = 0, disc_vao = 0, disc_buffer = 0, segment_vao = 0, segment_buffer = 0;

  GlContext(int w, int h) : width(w), height(h) {
    if (w <= 0 || h <= 0) throw std::runtime_error(fmt::format("Renderer: invalid image size {}x{}", w, h));
    const int attributes[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 0, OSMESA_STENCIL_BITS, 0,
                              OSMESA_ACCUM_BITS, 0, OSMESA_PROFILE, OSMESA_CORE_PROFILE,
                              OSMESA_CONTEXT_MAJOR_VERSION, 3, OSMESA_CONTEXT_MINOR_VERSION, 3, 0};
    context.reset(gl().CreateContextAttribs(attributes, nullptr));
    if (!context) throw std::runtime_error("Renderer: cannot create an OSMesa OpenGL 3.3 core-profile context");
    rgba.resize(std::size_t(w) * h * 4);
    make_current();
    disc_program = link_program(kDiscVertex, kDiscFragment);
    segment_program = link_program(kSegmentVertex, kSegmentFragment);
    const float corners[] = {-1, -1, 1, -1, -1, 1, 1, 1};
    gl().GenBuffers(1, &quad);
    gl().BindBuffer(GL_ARRAY_BUFFER, quad);
    gl().BufferData(GL_ARRAY_BUFFER, sizeof corners, corners, GL_STATIC_DRAW);
    disc_vao = instanced_vao(disc_buffer);
    instance_attribute(1, 4, GL_FLOAT, offsetof(DiscInstance, x), sizeof(DiscInstance));
    instance_attribute(2, 4, GL_UNSIGNED_BYTE, offsetof(DiscInstance, fill), sizeof(DiscInstance));
    segment_vao = instanced_vao(segment_buffer);
    instance_attribute(1, 4, GL_FLOAT, offsetof(SegmentInstance, x0), sizeof(SegmentInstance));
    instance_attribute(2, 1, GL_FLOAT, offsetof(SegmentInstance, half_width), sizeof(SegmentInstance));
    instance_attribute(3, 4, GL_UNSIGNED_BYTE, offsetof(SegmentInstance, color), sizeof(SegmentInstance));
    gl().BindVertexArray(0);
    if (const GLenum error = gl().GetError(); error != GL_NO_ERROR)
      throw std::runtime_error(fmt::format("Renderer: OpenGL setup failed (error 0x{:x})", error));
  }

  ~GlContext() {
    make_current();
    gl().DeleteVertexArrays(1, &disc_vao);
    gl().DeleteVertexArrays(1, &segment_vao);
    const GLuint buffers[] = {quad, disc_buffer, segment_buffer};
    gl().DeleteBuffers(3, buffers);
    gl().DeleteProgram(disc_program);
    gl().DeleteProgram(segment_program);
  }

  void make_current() {
    if (!gl().MakeCurrent(context.get(), rgba.data(), GL_UNSIGNED_BYTE, width, height))
      throw std::runtime_error(fmt::format("Renderer: cannot bind a {}x{} OSMesa buffer", width, height));
  }

  // A vertex array with the shared unit quad at location 0 and a fresh instance buffer bound.
  GLuint instanced_vao(GLuint& instance_buffer) {
    GLuint vao = 0;
    gl().GenVertexArrays(1, &vao);
    gl().BindVertexArray(vao);
    gl().BindBuffer(GL_ARRAY_BUFFER, quad);
    gl().EnableVertexAttribArray(0);
    gl().VertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, 0, nullptr);
    gl().GenBuffers(1, &instance_buffer);
    gl().BindBuffer(GL_ARRAY_BUFFER, instance_buffer);
    return vao;
  }

  // Makes this renderer's context current and clears the whole image.
  void begin() {
    make_current();
    gl().Viewport(0, 0, width, height);
    gl().Disable(GL_SCISSOR_TEST);
    gl().Disable(GL_DEPTH_TEST);
    gl().ClearColor(kBackground[0] / 255.f, kBackground[1] / 255.f, kBackground[2] / 255.f, 1.f);
    gl().Clear(GL_COLOR_BUFFER_BIT);
    gl().Enable(GL_BLEND);
    gl().BlendFunc(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
  }

  // Later drawing (and clear_box) stays inside `box` (image coordinates).
  void clip(Box box) {
    gl().Enable(GL_SCISSOR_TEST);
    gl().Scissor(box.x0, height - box.y1, std::max(0, box.width()), std::max(0, box.height()));
  }


  void set_view_uniforms(GLuint program, const Transform& t) {
    gl().UseProgram(program);
    gl().Uniform2f(gl().GetUniformLocation(program, "u_scale"), t.sx, t.sy);
    gl().Uniform2f(gl().GetUniformLocation(program, "u_offset"), t.ox, t.oy);
    gl().Uniform2f(gl().GetUniformLocation(program, "u_viewport"), float(width), float(height));
  }

  template <class Instance>
  void draw_instances(GLuint vao, GLuint buffer, std::span<const Instance> items) {
    if (items.empty()) return;
    gl().BindVertexArray(vao);
    gl().BindBuffer(GL_ARRAY_BUFFER, buffer);
    gl().BufferData(GL_ARRAY_BUFFER, GLsizeiptr(items.size_bytes()), items.data(), GL_STREAM_DRAW);
    gl().DrawArraysInstanced(GL_TRIANGLE_STRIP, 0, 4, GLsizei(items.size()));
    gl().BindVertexArray(0);
  }

  void draw_discs(std::span<const DiscInstance> discs, const Transform& t, float outline_px, float mark_px) {
    set_view_uniforms(disc_program, t);
    gl().Uniform1f(gl().GetUniformLocation(disc_program, "u_outline_px"), outline_px);
    gl().Uniform1f(gl().GetUniformLocation(disc_program, "u_mark_px"), mark_px);
    gl().Uniform3f(gl().GetUniformLocation(disc_program, "u_ink"), kInk[0] / 255.f, kInk[1] / 255.f, kInk[2] / 255.f);
    draw_instances(disc_vao, disc_buffer, discs);
  }

  void draw_segments(std::span<const SegmentInstance> segments, const Transform& t) {
    set_view_uniforms(segment_program, t);
    draw_instances(segment_vao, segment_buffer, segments);
  }

  // Waits for GL and returns the image top row first.
  Image read() {
    gl().Finish();
    Image image{width, height, std::vector<std::uint8_t>(std::size_t(width) * height * 3)};
    for (int y = 0; y < height; ++y) {
      const std::uint8_t* src = &rgba[std::size_t(height - 1 - y) * width * 4];
      std::uint8_t* dst = &image.rgb[std::size_t(y) * width * 3];
      for (int x = 0; x < width; ++x, src += 4, dst += 3) dst[0] = src[0], dst[1] = src[1], dst[2] = src[2];
    }
    return image;
  }
};

}  // namespace lagrain::render
