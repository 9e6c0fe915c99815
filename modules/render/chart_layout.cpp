// lagrain.render: where a chart puts everything — axes and ticks chosen from the data, a title that
// fits (shrunk, then wrapped), the plot area, and a legend placed where it covers no plotted point
// or line (inside the plot if any place is free, else beside it). draw_chart only follows it.
module;
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.render;
import :text;

namespace lagrain::render {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Axis {
  bool log = false;
  double lo = 0, hi = 1;  // in axis coordinates (log10 of the value on a log axis)
  std::vector<double> major, minor;
  std::vector<std::string> labels;
};

double axis_coordinate(double v, bool log) { return log ? (v > 0 ? std::log10(v) : kNaN) : v; }

// 1, 2 or 5 times a power of ten, at least `raw`.
double nice_step(double raw) {
  const double decade = std::pow(10.0, std::floor(std::log10(raw)));
  for (const double f : {1.0, 2.0, 5.0})
    if (raw <= f * decade * (1 + 1e-9)) return f * decade;
  return 10 * decade;
}

Axis make_axis(const std::vector<const std::vector<double>*>& data, bool log) {
  Axis axis;
  axis.log = log;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const auto* values : data)
    for (const double v : *values) {
      const double u = axis_coordinate(v, log);
      if (std::isfinite(u)) lo = std::min(lo, u), hi = std::max(hi, u);
    }
  if (!(lo <= hi)) lo = 0, hi = 1;  // no data
  if (log) {
    axis.lo = std::floor(lo + 1e-9);
    axis.hi = std::max(axis.lo + 1, std::ceil(hi - 1e-9));
    const int step = std::max(1, int(std::ceil((axis.hi - axis.lo) / 8)));
    for (int k = int(axis.lo); k <= int(axis.hi); k += step) {
      axis.major.push_back(k);
      axis.labels.push_back(format_number(std::pow(10.0, k)));
      if (step == 1)
        for (int m = 2; m <= 9 && k < axis.hi; ++m) axis.minor.push_back(k + std::log10(double(m)));
    }
    return axis;
  }
  if (hi - lo <= 1e-12 * std::max(std::abs(lo), std::abs(hi))) {  // one value: give it some room
    const double room = lo == 0 ? 1.0 : 0.1 * std::abs(lo);
    lo -= room, hi += room;
  }
  const double step = nice_step((hi - lo) / 6);  // 4 to 8 ticks
  const long first = long(std::floor(lo / step + 1e-9)), last = long(std::ceil(hi / step - 1e-9));
  axis.lo = first * step;
  axis.hi = last * step;
  for (long k = first; k <= last; ++k) {
    axis.major.push_back(k * step);
    axis.labels.push_back(format_tick(k == 0 ? 0.0 : k * step, step));
  }
  return axis;
}


// Axis coordinate to pixels along [p0, p1] (p1 < p0 for y, which points down).
double to_pixel(const Axis& a, double u, double p0, double p1) { return p0 + (u - a.lo) / (a.hi - a.lo) * (p1 - p0); }

// The finite points of a series in image pixels, split where a NaN (or a non-positive value on a
// log axis) interrupts it.
std::vector<Polyline> series_runs(const Series& series, const Axis& x, const Axis& y, const Rect& plot) {
  std::vector<Polyline> runs(1);
  const std::size_t n = std::min(series.x.size(), series.y.size());
  for (std::size_t i = 0; i < n; ++i) {
    const double u = axis_coordinate(series.x[i], x.log), v = axis_coordinate(series.y[i], y.log);
    if (std::isfinite(u) && std::isfinite(v))
      runs.back().push_back({to_pixel(x, u, plot.x0, plot.x1), to_pixel(y, v, plot.y1, plot.y0)});
    else if (!runs.back().empty())
      runs.emplace_back();
  }
  if (runs.back().empty()) runs.pop_back();
  return runs;
}

// Does the segment a-b pass through the rectangle? (Liang-Barsky clipping.)
bool segment_meets(Point a, Point b, const Rect& r) {
  double t0 = 0, t1 = 1;
  const double d[2] = {b[0] - a[0], b[1] - a[1]};
  const double lo[2] = {r.x0, r.y0}, hi[2] = {r.x1, r.y1};
  for (int k = 0; k < 2; ++k) {
    if (d[k] == 0) {
      if (a[k] < lo[k] || a[k] > hi[k]) return false;
      continue;
    }
    double ta = (lo[k] - a[k]) / d[k], tb = (hi[k] - a[k]) / d[k];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta), t1 = std::min(t1, tb);
    if (t0 > t1) return false;
  }
  return true;
}

// True if no drawn point (nor, for series drawn as lines, no segment) comes within the box.
bool clear_of_data(const Rect& box, const Chart& chart, const std::vector<std::vector<Polyline>>& runs) {
  for (std::size_t s = 0; s < runs.size(); ++s)
    for (const Polyline& run : runs[s])
      for (std::size_t i = 0; i < run.size(); ++i) {
        const Point p = run[i];
        if (p[0] >= box.x0 && p[0] <= box.x1 && p[1] >= box.y0 && p[1] <= box.y1) return false;
        if (chart.series[s].lines && i > 0 && segment_meets(run[i - 1], p, box)) return false;
      }
  return true;
}

Rect grown(const Rect& r, double by) { return {r.x0 - by, r.y0 - by, r.x1 + by, r.y1 + by}; }

// The title in lines of at most `width` pixels: shrunk first (to 70%), then wrapped at spaces,
// then shrunk again if one word alone is too long.
std::vector<std::string> fit_title(const std::string& title, double width, double& size) {
  const double full = text_width(title, size);
  if (full <= width) return {title};
  size = std::max(0.7 * size, size * width / full);
  std::vector<std::string> lines;
  std::istringstream words(title);
  for (std::string word; words >> word;) {
    if (!lines.empty() && text_width(lines.back() + " " + word, size) <= width) lines.back() += " " + word;
    else lines.push_back(word);
  }
  double widest = 0;
  for (const auto& line : lines) widest = std::max(widest, text_width(line, size));
  if (widest > width) size *= width / widest;
  return lines;
}

// Chart::auto_log_x: the first marked event within the first 1% of a non-negative x range.
bool squeezed_left(const Chart& chart) {
  double hi = 0, first = -1;
  for (const Series& s : chart.series)
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i])) continue;
      if (s.x[i] < 0) return false;
      hi = std::max(hi, s.x[i]);
      if (first < 0 && s.markers && !s.lines && i < s.y.size() && std::isfinite(s.y[i])) first = s.x[i];
    }
  return first > 0 && first < 0.01 * hi;
}

double auto_scale(int width, int height) { return std::max(0.5, std::min(width, height) / 360.0); }

}  // namespace

ChartLayout chart_layout(const Chart& chart, int width, int height, double scale) {
  ChartLayout l;
  l.width = width, l.height = height;
  const double u = l.scale = scale > 0 ? scale : auto_scale(width, height);
  l.line_width = 1.5 * u, l.marker_radius = 2.25 * u, l.tick = 5 * u;
  const double pad = 8 * u, gap = 4 * u, tick_font = 7 * u, label_font = 7.5 * u, legend_font = 7 * u;
  const double tick_h = font_metrics(tick_font).height(), label_h = font_metrics(label_font).height();
  std::vector<const std::vector<double>*> xs, ys;
  for (const Series& s : chart.series) xs.push_back(&s.x), ys.push_back(&s.y);
  l.log_x = chart.log_x || (chart.auto_log_x && squeezed_left(chart));
  l.log_y = chart.log_y;
  const Axis x = make_axis(xs, l.log_x), y = make_axis(ys, l.log_y);
  const std::string xlabel = chart.xlabel + (l.log_x && !chart.log_x && !chart.xlabel.empty() ? " (log scale)" : "");

  // 1. The title, then the plot area inside the tick labels and axis labels.
  double title_font = 9 * u, top = pad;
  std::vector<std::string> title_lines;
  if (!chart.title.empty()) title_lines = fit_title(chart.title, width - 2 * pad, title_font);
  const double title_h = font_metrics(title_font).height();
  for (const auto& line : title_lines) {
    const double w = text_width(line, title_font);
    l.texts.push_back({line, {(width - w) / 2, top, (width + w) / 2, top + title_h}, title_font, TextRole::title});
    top += title_h;
  }
  double ytick_w = 0;
  for (const auto& label : y.labels) ytick_w = std::max(ytick_w, text_width(label, tick_font));
  l.plot.x0 = pad + (chart.ylabel.empty() ? 0 : label_h + gap) + ytick_w + gap + l.tick;
  l.plot.y0 = title_lines.empty() ? pad + tick_h / 2 : top + 2 * gap;
  l.plot.x1 = width - std::max(pad, text_width(x.labels.back(), tick_font) / 2 + 2 * u);
  l.plot.y1 = height - (pad + (xlabel.empty() ? 0 : label_h + gap) + tick_h + gap + l.tick);
  l.plot.x1 = std::max(l.plot.x1, l.plot.x0 + 10);
  l.plot.y1 = std::max(l.plot.y1, l.plot.y0 + 10);

  // 2. The legend: the first place inside the plot clear of every point and line, else beside it.
  std::vector<int> named;
  double name_w = 0;
  for (std::size_t i = 0; i < chart.series.size(); ++i)
    if (!chart.series[i].name.empty())
      named.push_back(int(i)), name_w = std::max(name_w, text_width(chart.series[i].name, legend_font));
  const double row = 1.3 * font_metrics(legend_font).height(), sample = 24 * u, inset = 6 * u;
  const double lw = 4 * u + sample + 6 * u + name_w + 6 * u, lh = named.size() * row + 4 * u;
  auto place = [&](bool search) {
    for (const Series& s : chart.series) l.runs.push_back(series_runs(s, x, y, l.plot));
    if (named.empty() || !search) return;
    const Rect& p = l.plot;
    const double left = p.x0 + inset, right = p.x1 - inset - lw, upper = p.y0 + inset, lower = p.y1 - inset - lh;
    std::vector<Point> corners = {{right, upper}, {left, upper}, {right, lower}, {left, lower}};
    for (int j = 0; j <= 8; ++j)
      for (int i = 0; i <= 8; ++i) corners.push_back({left + i / 8.0 * (right - left), upper + j / 8.0 * (lower - upper)});
    if (right >= left && lower >= upper)
      for (const Point& c : corners) {
        const Rect box{c[0], c[1], c[0] + lw, c[1] + lh};
        if (clear_of_data(grown(box, l.marker_radius + l.line_width), chart, l.runs)) {
          l.legend = box;
          return;
        }
      }
    l.legend_outside = true;
  };
  place(true);
  if (l.legend_outside) {  // make room on the right and lay the series out again
    l.plot.x1 = std::max(l.plot.x0 + 10, width - pad - lw - 2 * gap);
    l.runs.clear();
    place(false);
    l.legend = {width - pad - lw, l.plot.y0, width - pad, l.plot.y0 + lh};
  }
  for (std::size_t r = 0; r < named.size(); ++r) {
    const std::string& name = chart.series[named[r]].name;
    const double tx = l.legend.x0 + 4 * u + sample + 6 * u, ty = l.legend.y0 + 2 * u + r * row + (row - font_metrics(legend_font).height()) / 2;
    l.texts.push_back({name, {tx, ty, tx + text_width(name, legend_font), ty + font_metrics(legend_font).height()},
                       legend_font, TextRole::legend, false, named[r]});
  }

  // 3. Ticks and their labels, the axis labels.
  for (std::size_t i = 0; i < x.major.size(); ++i) {
    const double px = to_pixel(x, x.major[i], l.plot.x0, l.plot.x1), w = text_width(x.labels[i], tick_font);
    const double ty = l.plot.y1 + l.tick + gap;
    l.x_ticks.push_back(px);
    l.texts.push_back({x.labels[i], {px - w / 2, ty, px + w / 2, ty + tick_h}, tick_font});
  }
  for (std::size_t i = 0; i < y.major.size(); ++i) {
    const double py = to_pixel(y, y.major[i], l.plot.y1, l.plot.y0), w = text_width(y.labels[i], tick_font);
    const double tx = l.plot.x0 - l.tick - gap - w;
    l.y_ticks.push_back(py);
    l.texts.push_back({y.labels[i], {tx, py - tick_h / 2, tx + w, py + tick_h / 2}, tick_font});
  }
  for (const double m : x.minor) l.x_minor.push_back(to_pixel(x, m, l.plot.x0, l.plot.x1));
  for (const double m : y.minor) l.y_minor.push_back(to_pixel(y, m, l.plot.y1, l.plot.y0));
  const double cx = (l.plot.x0 + l.plot.x1) / 2, cy = (l.plot.y0 + l.plot.y1) / 2;
  if (!xlabel.empty()) {
    const double w = text_width(xlabel, label_font), ty = l.plot.y1 + l.tick + gap + tick_h + gap;
    l.texts.push_back({xlabel, {cx - w / 2, ty, cx + w / 2, ty + label_h}, label_font, TextRole::xlabel});
  }
  if (!chart.ylabel.empty()) {
    const double w = text_width(chart.ylabel, label_font);
    l.texts.push_back({chart.ylabel, {pad, cy - w / 2, pad + label_h, cy + w / 2}, label_font, TextRole::ylabel, true});
  }
  return l;
}

FigureLayout figure_layout(const Figure& figure, int width, int height) {
  if (figure.panels.empty()) throw std::invalid_argument("figure_layout: a figure without panels");
  if (!figure.shares.empty() && figure.shares.size() != figure.panels.size())
    throw std::invalid_argument(fmt::format("figure_layout: {} shares for {} panels", figure.shares.size(), figure.panels.size()));
  std::vector<double> shares = figure.shares;
  if (shares.empty()) shares.assign(figure.panels.size(), 1.0);
  double total = 0;
  for (const double s : shares) {
    if (!(s > 0)) throw std::invalid_argument(fmt::format("figure_layout: share {} is not positive", s));
    total += s;
  }
  FigureLayout f;
  double before = 0, scale = std::numeric_limits<double>::infinity();
  for (std::size_t k = 0; k < shares.size(); ++k) {
    // Whole pixels: panel edges fall on pixel boundaries, and the last ends at the image's edge.
    const int x0 = int(std::lround(width * before / total)), x1 = int(std::lround(width * (before + shares[k]) / total));
    before += shares[k];
    f.panels.push_back({double(x0), 0.0, double(x1), double(height)});
    scale = std::min(scale, auto_scale(std::max(1, x1 - x0), height));  // the narrowest panel's
  }
  for (std::size_t k = 0; k < shares.size(); ++k)
    f.charts.push_back(chart_layout(figure.panels[k], std::max(1, int(f.panels[k].x1 - f.panels[k].x0)), height,
                                    figure.panels.size() > 1 ? scale : 0));
  return f;
}

}  // namespace lagrain::render
