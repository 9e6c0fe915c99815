// lagrain.render:text — the one text engine of frames and charts: cairo with DejaVu Sans loaded
// from a fixed file through FreeType (fontconfig never chooses), hinting off, grey antialiasing,
// so text is the same on every run and measures the same in PNG, SVG and PDF. Number formatting.
module;
#include <cairo-ft.h>
#include <cairo.h>
#include <ft2build.h>
#include FT_FREETYPE_H
#include <algorithm>
#include <cmath>
#include <numbers>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <fmt/format.h>
module lagrain.render:text;
import lagrain.render;
import :canvas;

namespace lagrain::render {

namespace {

cairo_font_face_t* font_face() {
  static cairo_font_face_t* face = [] {
    FT_Library library = nullptr;
    FT_Face ft = nullptr;
    const std::string file = font_file().string();
    if (FT_Init_FreeType(&library) != 0 || FT_New_Face(library, file.c_str(), 0, &ft) != 0)
      throw std::runtime_error(fmt::format("cannot load the font {} (Debian package fonts-dejavu-core)", file));
    return cairo_ft_font_face_create_for_ft_face(ft, 0);  // both live as long as the program
  }();
  return face;
}

cairo_font_options_t* font_options() {
  static cairo_font_options_t* options = [] {
    cairo_font_options_t* o = cairo_font_options_create();
    cairo_font_options_set_antialias(o, CAIRO_ANTIALIAS_GRAY);
    cairo_font_options_set_hint_style(o, CAIRO_HINT_STYLE_NONE);
    cairo_font_options_set_hint_metrics(o, CAIRO_HINT_METRICS_OFF);  // widths scale exactly with size
    return o;
  }();
  return options;
}

// A scaled font of `size` pixels for measuring without a surface; the caller destroys it.
cairo_scaled_font_t* scaled_font(double size) {
  cairo_matrix_t font_matrix, identity;
  cairo_matrix_init_scale(&font_matrix, size, size);
  cairo_matrix_init_identity(&identity);
  return cairo_scaled_font_create(font_face(), &font_matrix, &identity, font_options());
}

std::string strip_zeros(std::string s) {
  if (s.find('.') == std::string::npos) return s;
  while (s.back() == '0') s.pop_back();
  if (s.back() == '.') s.pop_back();
  return s;
}

}  // namespace

// Debian's fonts-dejavu-core (tools/setup installs it).
std::filesystem::path font_file() { return "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"; }

struct FontMetrics {
  double ascent = 0, descent = 0;
  double height() const { return ascent + descent; }
};

FontMetrics font_metrics(double size) {
  cairo_scaled_font_t* font = scaled_font(size);
  cairo_font_extents_t e;
  cairo_scaled_font_extents(font, &e);
  cairo_scaled_font_destroy(font);
  return {e.ascent, e.descent};
}

// Advance width of `text` at `size` pixels.
double text_width(std::string_view text, double size) {
  cairo_scaled_font_t* font = scaled_font(size);
  cairo_text_extents_t e;
  cairo_scaled_font_text_extents(font, std::string(text).c_str(), &e);
  cairo_scaled_font_destroy(font);
  return e.x_advance;
}

// Text whose box (advance by ascent + descent) has its top-left corner at (x, y); vertical text
// reads bottom to top, its box then text_width wide in y.
void show_text(cairo_t* cr, double x, double y, std::string_view text, double size, Rgb color, bool vertical = false) {
  cairo_save(cr);
  cairo_set_font_face(cr, font_face());
  cairo_set_font_size(cr, size);
  cairo_set_font_options(cr, font_options());
  cairo_set_source_rgb(cr, color[0] / 255.0, color[1] / 255.0, color[2] / 255.0);
  const FontMetrics m = font_metrics(size);
  if (vertical) {
    cairo_translate(cr, x + m.ascent, y + text_width(text, size));
    cairo_rotate(cr, -std::numbers::pi / 2);
    cairo_move_to(cr, 0, 0);
  } else {
    cairo_move_to(cr, x, y + m.ascent);
  }
  cairo_show_text(cr, std::string(text).c_str());
  cairo_restore(cr);
}

// Draws with cairo onto an RGB8 image (text over GL frames): copied into a cairo surface and back.
void paint_over(Image& image, const std::function<void(cairo_t*)>& draw) {
  cairo_surface_t* surface = cairo_image_surface_create(CAIRO_FORMAT_RGB24, image.width, image.height);
  unsigned char* data = cairo_image_surface_get_data(surface);
  const int stride = cairo_image_surface_get_stride(surface);
  cairo_surface_flush(surface);
  for (int y = 0; y < image.height; ++y) {
    auto* row = reinterpret_cast<std::uint32_t*>(data + std::size_t(y) * stride);
    const std::uint8_t* p = &image.rgb[std::size_t(y) * image.width * 3];
    for (int x = 0; x < image.width; ++x, p += 3) row[x] = std::uint32_t(p[0]) << 16 | std::uint32_t(p[1]) << 8 | p[2];
  }
  cairo_surface_mark_dirty(surface);
  cairo_t* cr = cairo_create(surface);
  draw(cr);
  cairo_destroy(cr);
  cairo_surface_flush(surface);
  for (int y = 0; y < image.height; ++y) {
    const auto* row = reinterpret_cast<const std::uint32_t*>(data + std::size_t(y) * stride);
    std::uint8_t* p = &image.rgb[std::size_t(y) * image.width * 3];
    for (int x = 0; x < image.width; ++x, p += 3)
      p[0] = std::uint8_t(row[x] >> 16), p[1] = std::uint8_t(row[x] >> 8), p[2] = std::uint8_t(row[x]);
  }
  cairo_surface_destroy(surface);
}

// Three significant digits, plain for 0.01..9999 and "1.2e-3" style outside.
std::string format_number(double v) {
  if (!std::isfinite(v)) return fmt::format("{}", v);
  if (v == 0) return "0";
  int exponent = int(std::floor(std::log10(std::abs(v))));
  if (exponent >= -2 && exponent <= 3) return strip_zeros(fmt::format("{:.{}f}", v, std::max(0, 2 - exponent)));
  std::string mantissa = strip_zeros(fmt::format("{:.2f}", v / std::pow(10.0, exponent)));
  if (mantissa == "10" || mantissa == "-10") {  // rounding carried into the next decade
    mantissa = v < 0 ? "-1" : "1";
    ++exponent;
  }
  return fmt::format("{}e{}", mantissa, exponent);
}

// A tick on an axis with spacing `step`: as many decimals as the step needs.
std::string format_tick(double v, double step) {
  const double magnitude = std::abs(v);
  if (v == 0) return "0";
  if (magnitude < 1e-3 || magnitude >= 1e5) return format_number(v);
  const int decimals = std::max(0, int(-std::floor(std::log10(step) + 1e-9)));
  return fmt::format("{:.{}f}", v, decimals);
}

}  // namespace lagrain::render
