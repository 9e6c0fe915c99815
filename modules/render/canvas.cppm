// lagrain.render:canvas — what every drawing file shares: colours, pixel boxes, filling an Image.
module;
#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <fmt/format.h>
module lagrain.render:canvas;
import lagrain.render;

namespace lagrain::render {

using Rgb = std::array<std::uint8_t, 3>;
using Rgba = std::array<std::uint8_t, 4>;

constexpr Rgb kBackground{255, 255, 255};
constexpr Rgb kInk{25, 25, 25};             // text, outlines, rotation marks, axes
constexpr Rgb kNoValue{170, 170, 170};      // grains whose value is NaN
constexpr Rgb kLegendFrame{150, 150, 150};
constexpr Rgb kGrid{225, 225, 225};
constexpr Rgba kBond{70, 70, 70, 150};
constexpr Rgba kBrokenBond{215, 25, 25, 230};
constexpr Rgba kContact{235, 0, 235, 240};  // magenta: apart from viridis, grey bonds and red stubs
constexpr Rgba kSlipping{255, 140, 0, 250};  // orange: a contact that slips, apart from sticking magenta

// Half-open pixel rectangle in image coordinates (y down).
struct Box {
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  int width() const { return x1 - x0; }
  int height() const { return y1 - y0; }
};

void fill_rect(Image& image, Box box, Rgb color) {
  const int x0 = std::max(box.x0, 0), x1 = std::min(box.x1, image.width);
  const int y0 = std::max(box.y0, 0), y1 = std::min(box.y1, image.height);
  for (int y = y0; y < y1; ++y)
    for (int x = x0; x < x1; ++x) std::copy(color.begin(), color.end(), &image.rgb[3 * (std::size_t(y) * image.width + x)]);
}

// An outline `thickness` pixels wide just outside `box`, so the box's content stays visible.
void frame_rect(Image& image, Box box, int thickness, Rgb color) {
  const int t = thickness;
  fill_rect(image, {box.x0 - t, box.y0 - t, box.x1 + t, box.y0}, color);
  fill_rect(image, {box.x0 - t, box.y1, box.x1 + t, box.y1 + t}, color);
  fill_rect(image, {box.x0 - t, box.y0, box.x0, box.y1}, color);
  fill_rect(image, {box.x1, box.y0, box.x1 + t, box.y1}, color);
}

void check_image(const Image& image, const char* who) {
  if (image.width <= 0 || image.height <= 0 || image.rgb.size() != std::size_t(image.width) * image.height * 3)
    throw std::invalid_argument(fmt::format("{}: image of {}x{} pixels has {} bytes", who, image.width, image.height,
                                            image.rgb.size()));
}

}  // namespace lagrain::render
