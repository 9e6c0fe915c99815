// lagrain.render: frames of a state. GL draws the discs and bonds; the colour bar is filled on the
// CPU, and the caption and colour bar labels are drawn by cairo over the read-back image.
module;
#include <cairo.h>
#include <algorithm>
#include <span>
#include <functional>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.render;
import :canvas;
import :text;
import :gl;

namespace lagrain::render {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Text legible at any size: 1 up to 360 px, 2 at 720 px, and so on.
int text_scale(int width, int height) { return std::max(1, int(std::lround(std::min(width, height) / 360.0))); }

// Where draw() puts things; depends only on the image size, so frames of a run line up.
struct FrameLayout {
  int scale = 1, pad = 8;
  double font = 8;                    // caption and colour bar text, pixels
  Box plot, bar;
  int tick_label_x = 0, label_x = 0;  // colour bar tick numbers, rotated label
};

FrameLayout frame_layout(int width, int height) {
  FrameLayout l;
  const int s = l.scale = text_scale(width, height);
  l.pad = 8 * s;
  l.font = 7.5 * s;
  const int text_height = int(std::ceil(font_metrics(l.font).height()));
  const int caption_band = l.pad + text_height + l.pad;
  l.label_x = width - l.pad - text_height;
  l.tick_label_x = l.label_x - 6 * s - int(std::ceil(text_width("-1.23e-3", l.font)));  // the widest number
  l.bar = {l.tick_label_x - 8 * s - 14 * s, caption_band + 4 * s, l.tick_label_x - 8 * s, height - l.pad - 4 * s};
  l.plot = {l.pad, caption_band, l.bar.x0 - 12 * s, height - l.pad};
  return l;
}

// World to image pixels: x_image = scale * x + ox, y_image = oy - scale * y.
struct WorldMap {
  double scale = 1, ox = 0, oy = 0;
};

WorldMap world_map(const FrameLayout& layout, const View& view) {
  const double w = view.xmax > view.xmin ? view.xmax - view.xmin : 1.0;
  const double h = view.ymax > view.ymin ? view.ymax - view.ymin : 1.0;
  const double cx = 0.5 * (view.xmin + view.xmax), cy = 0.5 * (view.ymin + view.ymax);
  const Box& p = layout.plot;
  WorldMap m;
  m.scale = std::max(1e-12, std::min(p.width() / w, p.height() / h));
  m.ox = 0.5 * (p.x0 + p.x1) - m.scale * cx;
  m.oy = 0.5 * (p.y0 + p.y1) + m.scale * cy;
  return m;
}

// Image y points down, GL's up: y_gl = height - y_image.
Transform gl_transform(const WorldMap& m, int height) {
  return {float(m.scale), float(m.scale), float(m.ox), float(height - m.oy)};
}

void check_frame(const Frame& f) {
  const std::size_t n = f.x.size();
  auto fits = [n](std::size_t size) { return size == n || size == 0; };
  if (f.y.size() != n || f.radius.size() != n || !fits(f.rotation.size()) || !fits(f.value.size()))
    throw std::invalid_argument(fmt::format(
        "Frame: x, y, radius (and rotation, value unless empty) need one entry per grain: sizes {}, {}, {}, {}, {}",
        n, f.y.size(), f.radius.size(), f.rotation.size(), f.value.size()));
  if (!f.broken.empty() && f.broken.size() != f.bonds.size())
    throw std::invalid_argument(fmt::format("Frame: {} broken flags for {} bonds", f.broken.size(), f.bonds.size()));
  for (const auto* list : {&f.bonds, &f.contacts})
    for (const auto& [a, b] : *list)
      if (a < 0 || b < 0 || std::size_t(a) >= n || std::size_t(b) >= n)
        throw std::invalid_argument(fmt::format("Frame: {} ({}, {}) names a grain outside 0..{}",
                                                list == &f.bonds ? "bond" : "contact", a, b, n - 1));
}

// The colour bar's gradient and ticks on the CPU, its numbers, its label and the caption by cairo.
void draw_annotations(Image& image, const FrameLayout& l, const View& view, const std::string& caption) {
  const Box& bar = l.bar;
  const int s = l.scale;
  for (int y = bar.y0; y < bar.y1; ++y) {
    const double t = 1.0 - (y + 0.5 - bar.y0) / bar.height();
    fill_rect(image, {bar.x0, y, bar.x1, y + 1}, colormap(t));
  }
  frame_rect(image, bar, s, kInk);
  std::vector<int> tick_y;
  for (const double t : {0.0, 0.5, 1.0}) {
    tick_y.push_back(std::min(bar.y1 - s, int(std::lround(bar.y1 - t * bar.height()))));
    fill_rect(image, {bar.x1, tick_y.back(), bar.x1 + 5 * s, tick_y.back() + s}, kInk);
  }
  const FontMetrics m = font_metrics(l.font);
  paint_over(image, [&](cairo_t* cr) {
    for (int k = 0; k < 3; ++k) {
      const double value = view.vmin + 0.5 * k * (view.vmax - view.vmin);
      show_text(cr, l.tick_label_x, tick_y[k] + 0.5 * s - m.height() / 2, format_number(value), l.font, kInk);
    }
    const double label_length = text_width(view.label, l.font);
    show_text(cr, l.label_x, (bar.y0 + bar.y1 - label_length) / 2, view.label, l.font, kInk, true);
    // A caption longer than the room left of the colour bar is shrunk to fit (to 60% at most).
    const double room = l.bar.x0 - 2 * l.pad, width = text_width(caption, l.font);
    show_text(cr, l.pad, l.pad, caption, width > room ? std::max(0.6, room / width) * l.font : l.font, kInk);
  });
}

}  // namespace

struct Renderer::Impl {
  int width, height;
  GlContext gl;
  Impl(int w, int h) : width(w), height(h), gl(w, h) {}
};

Renderer::Renderer(int width, int height) : impl_(std::make_unique<Impl>(width, height)) {}
Renderer::~Renderer() = default;
int Renderer::width() const { return impl_->width; }
int Renderer::height() const { return impl_->height; }

std::array<double, 2> Renderer::world_to_pixel(const View& view, double x, double y) const {
  const WorldMap m = world_map(frame_layout(impl_->width, impl_->height), view);
  return {m.scale * x + m.ox, m.oy - m.scale * y};
}

Image Renderer::chart(const Chart& chart) { return draw_chart(chart, impl_->width, impl_->height); }

Image Renderer::draw(const Frame& frame, const View& view) {
  check_frame(frame);
  GlContext& gl = impl_->gl;
  const FrameLayout layout = frame_layout(impl_->width, impl_->height);
  const WorldMap map = world_map(layout, view);
  const std::size_t n = frame.x.size();
  const double span = view.vmax - view.vmin;

  std::vector<DiscInstance> discs(n);
  double radius_sum = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const double v = frame.value.empty() ? kNaN : frame.value[k];
    const Rgb c = std::isnan(v) ? kNoValue : colormap(span != 0 ? (v - view.vmin) / span : 0.5);
    discs[k] = {float(frame.x[k]), float(frame.y[k]), float(frame.radius[k]),
                frame.rotation.empty() ? 0.f : float(frame.rotation[k]), {c[0], c[1], c[2], 255}};
    radius_sum += frame.radius[k];
  }
  // Bond width follows the typical grain size in pixels, so dense lattices are not buried in lines.
  const double radius_px = n ? map.scale * radius_sum / n : 0;
  const float bond_half_width = float(std::min(0.75 * layout.scale, 0.08 * radius_px));
  std::vector<SegmentInstance> bonds;
  bonds.reserve(frame.bonds.size() + 8);
  for (std::size_t b = 0; b < frame.bonds.size(); ++b) {
    const auto [i, j] = frame.bonds[b];
    const float xi = float(frame.x[i]), yi = float(frame.y[i]), xj = float(frame.x[j]), yj = float(frame.y[j]);
    if (frame.broken.empty() || !frame.broken[b]) {
      bonds.push_back({xi, yi, xj, yj, bond_half_width, kBond});
      continue;
    }
    // A broken bond: two red stubs from the grains towards each other with a gap between.
    const float stub = 0.35f;
    bonds.push_back({xi, yi, xi + stub * (xj - xi), yi + stub * (yj - yi), 1.5f * bond_half_width, kBrokenBond});
    bonds.push_back({xj, yj, xj + stub * (xi - xj), yj + stub * (yi - yj), 1.5f * bond_half_width, kBrokenBond});
  }
  for (std::size_t c = 0; c < frame.contacts.size(); ++c) {  // thinner than bonds, drawn over them
    const auto [i, j] = frame.contacts[c];
    const bool slips = c < frame.slipping.size() && frame.slipping[c];
    bonds.push_back({float(frame.x[i]), float(frame.y[i]), float(frame.x[j]), float(frame.y[j]),
                     (slips ? 1.0f : 0.6f) * bond_half_width, slips ? kSlipping : kContact});
  }

  const Transform t = gl_transform(map, impl_->height);
  gl.begin();
  gl.clip(layout.plot);
  gl.draw_discs(discs, t, 1.0f * layout.scale, 1.25f * layout.scale);
  gl.draw_segments(bonds, t);
  Image image = gl.read();
  draw_annotations(image, layout, view, frame.caption);
  return image;
}

}  // namespace lagrain::render
