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

class Renderer {
 public:
  Renderer(int width, int height);  // throws std::runtime_error if no OSMesa context
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;
  Image draw(const Frame& frame, const View& view);
 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Writes atomically (temporary file, then rename); throws std::runtime_error naming the path.
void write_png(const std::filesystem::path& file, const Image& image);

}  // namespace lagrain::render
