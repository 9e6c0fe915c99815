// lagrain.render: charts drawn by cairo from their layout, one drawing for every format: pixels
// (PNG through our encoder), SVG and PDF (vector, text as glyph outlines of the one font).
module;
#include <cairo-pdf.h>
#include <cairo-svg.h>
#include <cairo.h>
#include <algorithm>
#include <functional>
#include <numbers>
#include <cstdint>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.render;
import :canvas;
import :text;
import :files;

namespace lagrain::render {

namespace {

void set_colour(cairo_t* cr, Rgb c) { cairo_set_source_rgb(cr, c[0] / 255.0, c[1] / 255.0, c[2] / 255.0); }

void line(cairo_t* cr, double x0, double y0, double x1, double y1) {
  cairo_move_to(cr, x0, y0);
  cairo_line_to(cr, x1, y1);
}

// A series' look: solid or dashed line, markers; a legend sample is the same at its own points.
void draw_series(cairo_t* cr, const Series& s, const std::vector<Polyline>& runs, const ChartLayout& l) {
  set_colour(cr, s.color);
  if (s.lines) {
    cairo_set_line_width(cr, l.line_width);
    const double dash[] = {6 * l.scale, 4 * l.scale};
    cairo_set_dash(cr, dash, s.dashed ? 2 : 0, 0);
    for (const Polyline& run : runs) {
      if (run.size() < 2) continue;
      cairo_move_to(cr, run[0][0], run[0][1]);
      for (std::size_t i = 1; i < run.size(); ++i) cairo_line_to(cr, run[i][0], run[i][1]);
      cairo_stroke(cr);
    }
    cairo_set_dash(cr, nullptr, 0, 0);
  }
  if (s.markers)
    for (const Polyline& run : runs)
      for (const Point& p : run) {
        cairo_new_sub_path(cr);
        cairo_arc(cr, p[0], p[1], l.marker_radius, 0, 2 * std::numbers::pi);
        cairo_fill(cr);
      }
}

void paint_chart(cairo_t* cr, const Chart& chart, const ChartLayout& l) {
  const double u = l.scale;
  const Rect& p = l.plot;
  set_colour(cr, kBackground);
  cairo_paint(cr);
  cairo_set_line_cap(cr, CAIRO_LINE_CAP_ROUND);
  cairo_set_line_join(cr, CAIRO_LINE_JOIN_ROUND);

  // Grid, then the series clipped to the plot (grown so that points on the limits are whole).
  set_colour(cr, kGrid);
  cairo_set_line_width(cr, 0.5 * u);
  for (const double x : l.x_ticks) line(cr, x, p.y0, x, p.y1);
  for (const double y : l.y_ticks) line(cr, p.x0, y, p.x1, y);
  cairo_stroke(cr);
  cairo_save(cr);
  const double room = l.marker_radius + l.line_width;
  cairo_rectangle(cr, p.x0 - room, p.y0 - room, p.x1 - p.x0 + 2 * room, p.y1 - p.y0 + 2 * room);
  cairo_clip(cr);
  for (std::size_t s = 0; s < chart.series.size(); ++s) draw_series(cr, chart.series[s], l.runs[s], l);
  cairo_restore(cr);

  // Axes box and ticks.
  set_colour(cr, kInk);
  cairo_set_line_width(cr, u);
  cairo_set_line_cap(cr, CAIRO_LINE_CAP_BUTT);
  cairo_rectangle(cr, p.x0 - u / 2, p.y0 - u / 2, p.x1 - p.x0 + u, p.y1 - p.y0 + u);
  for (const double x : l.x_ticks) line(cr, x, p.y1 + u, x, p.y1 + l.tick);
  for (const double y : l.y_ticks) line(cr, p.x0 - u, y, p.x0 - l.tick, y);
  for (const double x : l.x_minor) line(cr, x, p.y1 + u, x, p.y1 + l.tick / 2);
  for (const double y : l.y_minor) line(cr, p.x0 - u, y, p.x0 - l.tick / 2, y);
  cairo_stroke(cr);

  if (!l.legend.empty()) {
    const Rect& g = l.legend;
    cairo_rectangle(cr, g.x0, g.y0, g.x1 - g.x0, g.y1 - g.y0);
    set_colour(cr, kBackground);
    cairo_fill_preserve(cr);
    set_colour(cr, kLegendFrame);
    cairo_set_line_width(cr, 0.5 * u);
    cairo_stroke(cr);
    cairo_set_line_cap(cr, CAIRO_LINE_CAP_ROUND);
    for (const TextBox& t : l.texts)
      if (t.role == TextRole::legend) {
        const double y = (t.box.y0 + t.box.y1) / 2, x1 = t.box.x0 - 6 * u, x0 = g.x0 + 4 * u;
        const Series& s = chart.series[t.series];
        draw_series(cr, s, {s.lines ? Polyline{{x0, y}, {x1, y}} : Polyline{{(x0 + x1) / 2, y}}}, l);
      }
  }
  for (const TextBox& t : l.texts) show_text(cr, t.box.x0, t.box.y0, t.text, t.size, kInk, t.vertical);
}

cairo_status_t append_bytes(void* out, const unsigned char* data, unsigned int length) {
  auto* bytes = static_cast<std::vector<std::uint8_t>*>(out);
  bytes->insert(bytes->end(), data, data + length);
  return CAIRO_STATUS_SUCCESS;
}

// cairo names the SVG's drawing "surfaceN" with N counting every surface of the process: the one
// surface of a chart is called "surface1", so the file does not depend on what was drawn before.
void number_surfaces(std::vector<std::uint8_t>& svg) {
  std::string text(svg.begin(), svg.end()), out;
  const std::string key = "id=\"surface";
  std::size_t at = 0;
  for (std::size_t hit; (hit = text.find(key, at)) != std::string::npos;) {
    std::size_t end = hit + key.size();
    while (end < text.size() && text[end] >= '0' && text[end] <= '9') ++end;
    out += text.substr(at, hit - at) + key + "1";
    at = end;
  }
  out += text.substr(at);
  svg.assign(out.begin(), out.end());
}

// The panels of a figure; a single chart is painted as it always was (no clip, no offset).
void paint_figure(cairo_t* cr, const Figure& figure, const FigureLayout& f) {
  if (figure.panels.size() == 1) return paint_chart(cr, figure.panels[0], f.charts[0]);
  for (std::size_t k = 0; k < figure.panels.size(); ++k) {
    const Rect& p = f.panels[k];
    cairo_save(cr);
    cairo_translate(cr, p.x0, p.y0);
    cairo_rectangle(cr, 0, 0, p.x1 - p.x0, p.y1 - p.y0);
    cairo_clip(cr);
    paint_chart(cr, figure.panels[k], f.charts[k]);
    cairo_restore(cr);
  }
}

// A vector document of the figure, in memory; pixels are points (1/72 in).
std::vector<std::uint8_t> vector_figure(const Figure& figure, const FigureLayout& f, int width, int height, bool pdf) {
  std::vector<std::uint8_t> bytes;
  cairo_surface_t* surface = pdf ? cairo_pdf_surface_create_for_stream(append_bytes, &bytes, width, height)
                                 : cairo_svg_surface_create_for_stream(append_bytes, &bytes, width, height);
  if (pdf) {  // fixed metadata: the file must not change from one run to the next
    cairo_pdf_surface_set_metadata(surface, CAIRO_PDF_METADATA_CREATOR, "lagrain");
    cairo_pdf_surface_set_metadata(surface, CAIRO_PDF_METADATA_CREATE_DATE, "2000-01-01T00:00:00Z");
  }
  cairo_t* cr = cairo_create(surface);
  paint_figure(cr, figure, f);
  cairo_destroy(cr);
  cairo_surface_finish(surface);
  const cairo_status_t status = cairo_surface_status(surface);
  cairo_surface_destroy(surface);
  if (status != CAIRO_STATUS_SUCCESS)
    throw std::runtime_error(fmt::format("cairo cannot draw the chart: {}", cairo_status_to_string(status)));
  if (!pdf) number_surfaces(bytes);
  return bytes;
}

}  // namespace

Image draw_figure(const Figure& figure, int width, int height) {
  if (width <= 0 || height <= 0) throw std::invalid_argument(fmt::format("draw_chart: size {}x{}", width, height));
  const FigureLayout f = figure_layout(figure, width, height);
  Image image{width, height, std::vector<std::uint8_t>(std::size_t(width) * height * 3, 255)};
  paint_over(image, [&](cairo_t* cr) { paint_figure(cr, figure, f); });
  return image;
}

void write_figure(const std::filesystem::path& stem, const Figure& figure, int width, int height) {
  std::filesystem::path file = stem;
  write_png(file.replace_extension(".png"), draw_figure(figure, width, height));
  const FigureLayout f = figure_layout(figure, width, height);
  write_atomically(file.replace_extension(".svg"), vector_figure(figure, f, width, height, false));
  write_atomically(file.replace_extension(".pdf"), vector_figure(figure, f, width, height, true));
}

Image draw_chart(const Chart& chart, int width, int height) { return draw_figure(Figure{{chart}, {}}, width, height); }

void write_chart(const std::filesystem::path& stem, const Chart& chart, int width, int height) {
  write_figure(stem, Figure{{chart}, {}}, width, height);
}

}  // namespace lagrain::render
