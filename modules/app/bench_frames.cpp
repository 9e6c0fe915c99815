// `lagrain bench`, last line: the time to draw and write one frame of a large lattice, the other
// per-step cost of a rendered run. The benchmark scene lives here, not in lagrain.render.
module;
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <system_error>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.io;
import lagrain.render;

namespace lagrain::app {

namespace {

struct LatticeScene {
  render::Frame frame;
  render::View view;
};

// A square lattice of about n grains of radius 0.5 touching their neighbours, bonded to them,
// slightly rotated, with a smooth value field and a few broken bonds.
LatticeScene lattice_scene(int n_grains) {
  const int side = std::max(1, int(std::lround(std::sqrt(double(std::max(1, n_grains))))));
  LatticeScene scene;
  render::Frame& f = scene.frame;
  for (int j = 0; j < side; ++j)
    for (int i = 0; i < side; ++i) {
      f.x.push_back(i);
      f.y.push_back(j);
      f.radius.push_back(0.5);
      f.rotation.push_back(0.6 * std::sin(0.05 * i) * std::cos(0.07 * j));
      f.value.push_back(0.5 + 0.5 * std::sin(0.03 * i + 0.04 * j));
      const int k = j * side + i;
      if (i + 1 < side) f.bonds.push_back({k, k + 1});
      if (j + 1 < side) f.bonds.push_back({k, k + side});
    }
  for (std::size_t b = 0; b < f.bonds.size(); ++b) f.broken.push_back(b % 97 == 0);
  f.caption = fmt::format("benchmark   {} grains   {} bonds", f.x.size(), f.bonds.size());
  scene.view = {-0.5, -0.5, side - 0.5, side - 0.5, 0.0, 1.0, "value"};
  return scene;
}

template <class F>
double median_seconds(int repeats, F&& run) {
  std::vector<double> seconds;
  for (int r = 0; r < std::max(1, repeats); ++r) {
    const auto start = std::chrono::steady_clock::now();
    run();
    seconds.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  return io::median(seconds);
}

}  // namespace

void bench_frames(int grains, int width, int height, int repeats) {
  const LatticeScene scene = lattice_scene(grains);
  render::Renderer renderer(width, height);
  render::Image image = renderer.draw(scene.frame, scene.view);  // warm-up: shaders compile on first use
  const double draw = median_seconds(repeats, [&] { image = renderer.draw(scene.frame, scene.view); });
  const std::filesystem::path file = std::filesystem::temp_directory_path() /
      fmt::format("lagrain-bench-{}.png", std::chrono::steady_clock::now().time_since_epoch().count());
  const double png = median_seconds(repeats, [&] { render::write_png(file, image); });
  std::error_code ignored;
  std::filesystem::remove(file, ignored);
  std::printf("render of %zu grains at %dx%d, median of %d: frame %.3f s (draw and readback), PNG write %.3f s\n",
              scene.frame.x.size(), width, height, repeats, draw, png);
}

}  // namespace lagrain::app
