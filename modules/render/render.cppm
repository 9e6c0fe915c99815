// lagrain.render — offscreen OSMesa drawing of equilibrium states, charts drawn with cairo (PNG,
// SVG and PDF), PNG/APNG files. Knows nothing of the mechanics: it draws what it is handed.
// One idea per file: colormap.cpp, text (cairo and the DejaVu font), gl (the OSMesa context),
// frame.cpp, chart_layout.cpp / chart.cpp, image_files.cpp.
module;
#include <array>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>
export module lagrain.render;

export namespace lagrain::render {

// One state to draw: current centres, radii and rotations, bonds between grains, one scalar per
// grain that is coloured.
struct Frame {
  std::vector<double> x, y, radius, rotation;
  std::vector<std::array<int, 2>> bonds;
  std::vector<std::uint8_t> broken;   // per bond: 1 = broken (drawn differently); may be empty
  std::vector<std::array<int, 2>> contacts;  // touching grains: thin magenta lines between their centres
  std::vector<std::uint8_t> slipping;  // per contact: 1 = at the Coulomb bound, drawn wider in orange; may be empty
  std::vector<double> value;          // per grain, coloured on the colour map
  std::string caption;                // e.g. "step 12   lambda = 0.35"
};

// Fixed for a whole run so frames animate without jumping.
struct View {
  double xmin = 0, ymin = 0, xmax = 1, ymax = 1;  // world rectangle that must be visible
  double vmin = 0, vmax = 1;                      // colour scale
  std::string label;                              // colour bar label, e.g. "energy density"
};

// An RGB8 image, row 0 at the top.
struct Image {
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;
};

// One curve of a chart; NaN in x or y splits the line.
struct Series {
  std::string name;                      // legend entry; empty = not in the legend
  std::vector<double> x, y;
  std::array<std::uint8_t, 3> color{0, 0, 0};
  bool dashed = false;
  bool lines = true;
  bool markers = false;
};

struct Chart {
  std::string title, xlabel, ylabel;
  std::vector<Series> series;
  bool log_x = false, log_y = false;     // non-positive values are left out on a log axis
  // x goes on a log axis (and its label says so) when the first point of a markers-only series
  // (the marked events) lies within the first 1% of an x range that has no negative value: on a
  // linear axis all before it would be squeezed against the left edge.
  bool auto_log_x = false;
};

// A rectangle in image pixels (x right, y down from the top-left corner).
struct Rect {
  double x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  bool empty() const { return !(x1 > x0 && y1 > y0); }
};
using Point = std::array<double, 2>;
using Polyline = std::vector<Point>;

// A piece of text where the chart puts it: its box (advance width by ascent + descent).
enum class TextRole { title, xlabel, ylabel, tick, legend };
struct TextBox {
  std::string text;
  Rect box;
  double size = 0;          // font size in pixels
  TextRole role = TextRole::tick;
  bool vertical = false;    // read bottom to top
  int series = -1;          // legend entries: the series they name
};

// Where draw_chart puts everything, so that tests (and callers) can check it: the plot area, the
// legend (empty if no series is named), every text, every series' drawn points as polylines.
struct ChartLayout {
  int width = 0, height = 0;
  double scale = 1;                      // the chart's unit: text, lines and gaps grow with it
  double line_width = 1, marker_radius = 1, tick = 1;  // pixels
  Rect plot, legend;
  bool legend_outside = false;           // no free place inside the plot: beside it, on the right
  bool log_x = false, log_y = false;     // the axes as drawn (auto_log_x decided)
  std::vector<TextBox> texts;            // title lines, axis labels, tick labels, legend entries
  std::vector<std::vector<Polyline>> runs;  // per series: its finite points in pixels, split at NaN
  std::vector<double> x_ticks, y_ticks;  // pixel positions of the major ticks
  std::vector<double> x_minor, y_minor;  // and of the minor ones (log axes)
};

// `scale`: the unit of text, lines and gaps (0: from the image, min(width, height) / 360; a figure
// gives all its panels one, so that their texts match).
ChartLayout chart_layout(const Chart& chart, int width, int height, double scale = 0);
// The chart as pixels (antialiased, drawn by cairo with DejaVu Sans).
Image draw_chart(const Chart& chart, int width, int height);
// STEM.png, STEM.svg and STEM.pdf beside each other (a STEM's extension is replaced), each written
// atomically; the SVG and PDF are vector graphics of the same drawing. Throws naming the file.
void write_chart(const std::filesystem::path& stem, const Chart& chart, int width, int height);

// Charts side by side in one image (panels), each laid out alone in its share of the width.
struct Figure {
  std::vector<Chart> panels;
  std::vector<double> shares;  // relative widths, one per panel; empty: equal
};
struct FigureLayout {
  std::vector<Rect> panels;           // each panel's place in the image
  std::vector<ChartLayout> charts;    // each panel's layout, in its own pixels (origin at its top left)
};
FigureLayout figure_layout(const Figure& figure, int width, int height);
Image draw_figure(const Figure& figure, int width, int height);
// As write_chart; a figure of one panel is byte for byte that chart.
void write_figure(const std::filesystem::path& stem, const Figure& figure, int width, int height);

class Renderer {
 public:
  Renderer(int width, int height);  // throws std::runtime_error if no OSMesa context
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;
  // Empty rotation counts as 0, empty or NaN value is drawn grey; mismatched sizes or bond indices
  // throw std::invalid_argument.
  Image draw(const Frame& frame, const View& view);
  Image chart(const Chart& chart);  // draw_chart at the frames' size
  // Where draw() puts a world point: image coordinates in pixels, x right, y down from the top.
  std::array<double, 2> world_to_pixel(const View& view, double x, double y) const;
  int width() const;
  int height() const;
 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Writes atomically (temporary file, then rename); throws std::runtime_error naming the path.
void write_png(const std::filesystem::path& file, const Image& image);
// Any PNG, converted to RGB8; throws std::runtime_error naming the path.
Image read_png(const std::filesystem::path& file);
// Animated PNG (plain viewers show the first frame), written atomically; frames of different sizes
// throw std::invalid_argument.
void write_apng(const std::filesystem::path& file, const std::vector<Image>& frames, int delay_ms);
// Box filter: each output pixel is the mean of factor x factor input pixels.
Image downscale(const Image& image, int factor);

// Viridis, t in [0, 1] (clamped; NaN counts as 0).
std::array<std::uint8_t, 3> colormap(double t);

// The font file every text is drawn with (a fixed file, not whatever fontconfig prefers).
std::filesystem::path font_file();

}  // namespace lagrain::render
