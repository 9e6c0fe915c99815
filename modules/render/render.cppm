// lagrain.render — offscreen OSMesa drawing of equilibrium states and charts, written as PNG.
// Knows nothing of the mechanics: it draws discs, bonds, colours and lines it is handed.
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
};

class Renderer {
 public:
  Renderer(int width, int height);  // throws std::runtime_error if no OSMesa context
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;
  // Empty rotation counts as 0, empty or NaN value is drawn grey; mismatched sizes or bond indices
  // throw std::invalid_argument.
  Image draw(const Frame& frame, const View& view);
  Image chart(const Chart& chart);  // the same size as the frames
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

// Median seconds of draw() (with readback) for a square lattice of about n_grains grains and its
// bonds; benchmark_png the same for write_png of such a frame.
double benchmark_frame(int n_grains, int width, int height, int repeats);
double benchmark_png(int n_grains, int width, int height, int repeats);

}  // namespace lagrain::render
