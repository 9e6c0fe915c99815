// lagrain.render: frames, charts, PNG and APNG files, checked on pixels and bytes.
#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <numbers>
#include <string>
#include <vector>
#include <zlib.h>
import lagrain.render;
import lagrain.testing;

using namespace lagrain::render;
namespace fs = std::filesystem;

namespace {

using Rgb = std::array<std::uint8_t, 3>;

// No X display may be used: OSMesa renders offscreen.
struct NoDisplay {
  NoDisplay() { unsetenv("DISPLAY"); }
} const no_display;

Rgb pixel(const Image& image, int x, int y) {
  const std::size_t i = (std::size_t(y) * image.width + x) * 3;
  return {image.rgb[i], image.rgb[i + 1], image.rgb[i + 2]};
}

Rgb pixel_at(const Image& image, std::array<double, 2> p) { return pixel(image, int(p[0]), int(p[1])); }

int max_channel_difference(Rgb a, Rgb b) {
  int d = 0;
  for (int c = 0; c < 3; ++c) d = std::max(d, std::abs(int(a[c]) - int(b[c])));
  return d;
}

bool is_dark(Rgb c) { return c[0] < 90 && c[1] < 90 && c[2] < 90; }

fs::path scratch_dir() {
  const fs::path dir = lagrain::testing::scratch("render");
  fs::create_directories(dir);
  return dir;
}

// One grain of radius 2 at the centre of a 10 x 10 world.
Frame single_grain(double value, double rotation) {
  Frame f;
  f.x = {5};
  f.y = {5};
  f.radius = {2};
  f.rotation = {rotation};
  f.value = {value};
  return f;
}

const View unit_view{0, 0, 10, 10, 0.0, 1.0, "value"};

// 5 x 3 grains, some rotated, bonded to their neighbours, two bonds broken.
Frame golden_scene() {
  Frame f;
  for (int j = 0; j < 3; ++j)
    for (int i = 0; i < 5; ++i) {
      f.x.push_back(i + 0.05 * j);
      f.y.push_back(j);
      f.radius.push_back(0.45);
      f.rotation.push_back(0.4 * (i - 2) + 0.9 * j);
      f.value.push_back((i + 5 * j) / 14.0);
      const int k = j * 5 + i;
      if (i < 4) f.bonds.push_back({k, k + 1});
      if (j < 2) f.bonds.push_back({k, k + 5});
    }
  f.broken.assign(f.bonds.size(), 0);
  f.broken[3] = f.broken[10] = 1;
  f.caption = "step 12   lambda = 0.35";
  return f;
}

const View golden_view{-0.6, -0.6, 4.7, 2.6, 0.0, 1.0, "energy"};

std::vector<std::uint8_t> file_bytes(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

std::uint32_t be32(const std::vector<std::uint8_t>& b, std::size_t at) {
  return std::uint32_t(b[at]) << 24 | std::uint32_t(b[at + 1]) << 16 | std::uint32_t(b[at + 2]) << 8 | b[at + 3];
}

}  // namespace

TEST_CASE("ImageHasTheRequestedSize", "[render]") {
  for (const auto [w, h] : {std::array{320, 200}, std::array{1280, 720}}) {
    Renderer renderer(w, h);
    const Image image = renderer.draw(single_grain(0.5, 0), unit_view);
    CHECK(image.width == w);
    CHECK(image.height == h);
    CHECK(image.rgb.size() == std::size_t(w) * h * 3);
    CHECK(renderer.width() == w);
  }
}

TEST_CASE("BackgroundIsWhiteWhereNoGrain", "[render]") {
  Renderer renderer(320, 200);
  const Image image = renderer.draw(single_grain(0.5, 0), unit_view);
  for (const auto [x, y] : {std::array{0, 0}, std::array{319, 199}, std::array{0, 199}})
    CHECK(pixel(image, x, y) == Rgb{255, 255, 255});
  // Inside the plot area, far from the grain.
  CHECK(pixel_at(image, renderer.world_to_pixel(unit_view, 0.5, 0.5)) == Rgb{255, 255, 255});
}

TEST_CASE("GrainIsFilledWithTheColourOfItsValue", "[render]") {
  Renderer renderer(640, 480);
  // Left of the centre: the rotation mark (angle 0) points right.
  auto fill = [&](double value) {
    return pixel_at(renderer.draw(single_grain(value, 0), unit_view), renderer.world_to_pixel(unit_view, 4.0, 5.0));
  };
  CHECK(max_channel_difference(fill(0.5), colormap(0.5)) <= 3);
  CHECK(max_channel_difference(fill(1.0), colormap(1.0)) <= 3);
  CHECK(max_channel_difference(fill(7.0), colormap(1.0)) <= 3);   // clamped
  CHECK(max_channel_difference(fill(-1.0), colormap(0.0)) <= 3);  // clamped
}

TEST_CASE("ColormapIsViridis", "[render]") {
  CHECK(colormap(0.0) == Rgb{68, 1, 84});
  CHECK(colormap(1.0) == Rgb{253, 231, 37});
  CHECK(colormap(-3.0) == colormap(0.0));
  CHECK(colormap(std::nan("")) == colormap(0.0));
  CHECK(colormap(9.0) == colormap(1.0));
}

TEST_CASE("RotationMarkPointsAlongTheRotation", "[render]") {
  Renderer renderer(640, 480);
  auto at = [&](const Image& image, double x, double y) { return pixel_at(image, renderer.world_to_pixel(unit_view, x, y)); };
  const Image zero = renderer.draw(single_grain(0.5, 0), unit_view);
  CHECK(is_dark(at(zero, 6.0, 5.0)));   // right of the centre
  CHECK(!is_dark(at(zero, 5.0, 6.0)));  // not above
  const Image quarter = renderer.draw(single_grain(0.5, std::numbers::pi / 2), unit_view);
  CHECK(is_dark(at(quarter, 5.0, 6.0)));   // above
  CHECK(!is_dark(at(quarter, 6.0, 5.0)));  // no longer right
}

TEST_CASE("BrokenBondsAreRed", "[render]") {
  Renderer renderer(640, 480);
  Frame f;
  f.x = {2, 8, 2, 8};
  f.y = {3, 3, 7, 7};
  f.radius = {0.5, 0.5, 0.5, 0.5};
  f.value = {0, 0, 0, 0};
  f.bonds = {{0, 1}, {2, 3}};
  f.broken = {0, 1};
  const Image image = renderer.draw(f, unit_view);
  const Rgb intact = pixel_at(image, renderer.world_to_pixel(unit_view, 3.5, 3.0));
  const Rgb broken = pixel_at(image, renderer.world_to_pixel(unit_view, 3.5, 7.0));
  CHECK(intact[0] < 200);
  CHECK(intact[0] == intact[2]);                     // grey
  CHECK(broken[0] > 150);
  CHECK(broken[1] < 100);                            // red
  CHECK(pixel_at(image, renderer.world_to_pixel(unit_view, 5.0, 7.0)) == Rgb{255, 255, 255});  // the gap
}

TEST_CASE("BadFrameIsRejected", "[render]") {
  Renderer renderer(64, 64);
  Frame f = single_grain(0.5, 0);
  f.bonds = {{0, 3}};
  CHECK_THROWS_WITH(renderer.draw(f, unit_view), Catch::Contains("bond (0, 3)"));
  CHECK_THROWS_AS(Renderer(0, 10), std::runtime_error);
}

TEST_CASE("PngRoundTripKeepsPixels", "[render]") {
  Image image{7, 5, {}};
  for (int i = 0; i < 7 * 5 * 3; ++i) image.rgb.push_back(std::uint8_t(i * 37 % 256));
  const fs::path file = scratch_dir() / "round-trip.png";
  write_png(file, image);
  CHECK(!fs::exists(fs::path(file.string() + ".tmp")));
  const Image back = read_png(file);
  CHECK(back.width == 7);
  CHECK(back.height == 5);
  CHECK(back.rgb == image.rgb);
  CHECK_THROWS_WITH(write_png(scratch_dir() / "no-such-dir" / "x.png", image), Catch::Contains("no-such-dir"));
  CHECK_THROWS_WITH(read_png(scratch_dir() / "missing.png"), Catch::Contains("missing.png"));
}

TEST_CASE("FrameMatchesGoldenImage", "[render]") {
  Renderer renderer(320, 240);
  const Image image = renderer.draw(golden_scene(), golden_view);
  const fs::path expected_file = fs::path(LAGRAIN_SOURCE_DIR) / "tests" / "data" / "expected-frame.png";
  if (std::getenv("LAGRAIN_UPDATE_GOLDEN")) write_png(expected_file, image);  // regenerate on purpose only
  write_png(scratch_dir() / "actual-frame.png", image);                         // to look at when this fails
  const Image expected = read_png(expected_file);
  REQUIRE(expected.width == image.width);
  REQUIRE(expected.height == image.height);
  double sum = 0;
  std::size_t far_off = 0;
  for (std::size_t i = 0; i < image.rgb.size(); i += 3) {
    int worst = 0;
    for (int c = 0; c < 3; ++c) {
      const int d = std::abs(int(image.rgb[i + c]) - int(expected.rgb[i + c]));
      sum += d;
      worst = std::max(worst, d);
    }
    far_off += worst > 32;
  }
  const double pixels = double(image.width) * image.height;
  CHECK(sum / (3 * pixels) < 2.0);
  CHECK(far_off < 0.01 * pixels);
}

TEST_CASE("ChartDrawsSeriesInThePlotArea", "[render]") {
  Renderer renderer(640, 400);
  Chart chart;
  chart.title = "load-displacement";
  chart.xlabel = "u";
  chart.ylabel = "lambda";
  Series curve{"path", {}, {}, {200, 30, 30}};
  for (int i = 0; i <= 50; ++i) {
    curve.x.push_back(i * 0.1);
    curve.y.push_back(i == 25 ? std::nan("") : std::sin(i * 0.1));
  }
  Series points{"steps", {0, 1, 2, 3}, {0.5, 0.2, -0.3, 0.1}, {20, 60, 200}, true, false, true};
  chart.series = {curve, points};
  const Image image = renderer.chart(chart);
  REQUIRE(image.width == 640);
  REQUIRE(image.height == 400);
  std::size_t red = 0, blue = 0, inked = 0;
  for (int y = 40; y < 340; ++y)
    for (int x = 80; x < 620; ++x) {
      const Rgb c = pixel(image, x, y);
      red += max_channel_difference(c, {200, 30, 30}) < 40;
      blue += max_channel_difference(c, {20, 60, 200}) < 40;
      inked += c != Rgb{255, 255, 255};
    }
  CHECK(red > 300);
  CHECK(blue > 30);
  CHECK(inked > 2000);
  write_png(scratch_dir() / "chart.png", image);
}

TEST_CASE("NanSplitsAChartLine", "[render]") {
  Renderer renderer(320, 240);
  // Ink of the plot area (grid lines, light grey, do not count): two of the four segments go.
  auto inked = [&](double middle) {
    const Chart chart{"", "", "", {Series{"", {0, 1, 2, 3, 4}, {0, 1, middle, 1, 0}}}};
    const Image image = renderer.chart(chart);
    const Rect plot = chart_layout(chart, 320, 240).plot;
    double ink = 0;
    for (int y = int(plot.y0) + 2; y < int(plot.y1) - 2; ++y)
      for (int x = int(plot.x0) + 2; x < int(plot.x1) - 2; ++x) ink += std::max(0, 200 - int(pixel(image, x, y)[0]));
    return ink;
  };
  const double whole = inked(0.5), split = inked(std::nan(""));  // 0.5: the middle segments off the axes
  CHECK(whole > 1000);
  CHECK(split < 0.75 * whole);
  CHECK(split > 0.25 * whole);
}

TEST_CASE("LogChartSkipsNonPositiveValues", "[render]") {
  Renderer renderer(320, 240);
  Chart chart;
  chart.log_x = chart.log_y = true;
  chart.series = {Series{"", {0, 1, 10, 100, 1000}, {-1, 1e-3, 1e-2, 1e-1, 1}, {0, 128, 0}}};
  const Image image = renderer.chart(chart);
  std::size_t green = 0;
  for (std::size_t i = 0; i < image.rgb.size(); i += 3)
    green += image.rgb[i] < 60 && image.rgb[i + 1] > 100 && image.rgb[i + 2] < 60;
  CHECK(green > 100);
}

TEST_CASE("ApngHasAnimationChunksAndAPlainFirstFrame", "[render]") {
  Renderer renderer(320, 240);
  std::vector<Image> frames;
  for (int step = 0; step < 3; ++step) {
    Frame f = golden_scene();
    for (double& r : f.rotation) r += 0.5 * step;
    frames.push_back(downscale(renderer.draw(f, golden_view), 2));
  }
  frames.push_back(frames.back());  // an unchanged frame must still be stored
  REQUIRE(frames[0].width == 160);
  const fs::path file = scratch_dir() / "anim.png";
  write_apng(file, frames, 200);
  CHECK(!fs::exists(fs::path(file.string() + ".tmp")));

  const std::vector<std::uint8_t> b = file_bytes(file);
  REQUIRE(b.size() > 8);
  CHECK(b[1] == 'P');
  std::vector<std::string> chunks;
  std::vector<std::uint32_t> sequence;
  for (std::size_t at = 8; at + 12 <= b.size();) {
    const std::uint32_t length = be32(b, at);
    const std::string type(b.begin() + at + 4, b.begin() + at + 8);
    chunks.push_back(type);
    if (type == "acTL") CHECK(be32(b, at + 8) == 4);
    if (type == "fcTL" || type == "fdAT") sequence.push_back(be32(b, at + 8));
    at += 12 + length;
  }
  const std::vector<std::string> expected = {"IHDR", "acTL", "fcTL", "IDAT", "fcTL", "fdAT", "fcTL",
                                             "fdAT", "fcTL", "fdAT", "IEND"};
  CHECK(chunks == expected);
  for (std::size_t i = 0; i < sequence.size(); ++i) CHECK(sequence[i] == i);

  const Image first = read_png(file);  // libpng without APNG support reads the first frame
  CHECK(first.width == 160);
  CHECK(first.rgb == frames[0].rgb);

  // Every frame decoded: each fcTL rectangle's fdAT data is a PNG stream of its own (IHDR of the
  // rectangle, the data as IDAT), read by libpng and put on the canvas (dispose none, blend source);
  // after each frame the canvas is that frame, pixel for pixel.
  Image canvas = first;
  std::size_t decoded = 1;
  std::array<std::uint32_t, 4> rect{};  // width, height, x0, y0 of the last fcTL
  const auto chunk = [](std::vector<std::uint8_t>& png, const char* type, const std::uint8_t* data, std::size_t n) {
    for (int shift = 24; shift >= 0; shift -= 8) png.push_back(std::uint8_t(n >> shift));
    const std::size_t start = png.size();
    png.insert(png.end(), type, type + 4);
    png.insert(png.end(), data, data + n);
    const auto crc = std::uint32_t(crc32(0, png.data() + start, uInt(png.size() - start)));
    for (int shift = 24; shift >= 0; shift -= 8) png.push_back(std::uint8_t(crc >> shift));
  };
  for (std::size_t at = 8, frame_of_fdat = 0; at + 12 <= b.size();) {
    const std::uint32_t length = be32(b, at);
    const std::string type(b.begin() + at + 4, b.begin() + at + 8);
    if (type == "fcTL")
      for (int k = 0; k < 4; ++k) rect[k] = be32(b, at + 12 + 4 * k);
    if (type == "fdAT") {
      ++frame_of_fdat;
      INFO("frame " << frame_of_fdat << ": " << rect[0] << "x" << rect[1] << " at " << rect[2] << "," << rect[3]);
      REQUIRE(rect[2] + rect[0] <= 160u);
      REQUIRE(rect[3] + rect[1] <= std::uint32_t(frames[0].height));
      std::vector<std::uint8_t> png = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'}, ihdr;
      for (const std::uint32_t v : {rect[0], rect[1]})
        for (int shift = 24; shift >= 0; shift -= 8) ihdr.push_back(std::uint8_t(v >> shift));
      ihdr.insert(ihdr.end(), {8, 2, 0, 0, 0});
      chunk(png, "IHDR", ihdr.data(), ihdr.size());
      chunk(png, "IDAT", b.data() + at + 12, length - 4);  // fdAT: a sequence number, then IDAT's data
      chunk(png, "IEND", nullptr, 0);
      const fs::path part = scratch_dir() / "anim-part.png";
      std::ofstream(part, std::ios::binary).write(reinterpret_cast<const char*>(png.data()), std::streamsize(png.size()));
      const Image piece = read_png(part);
      REQUIRE(piece.width == int(rect[0]));
      for (std::uint32_t y = 0; y < rect[1]; ++y)
        std::copy_n(piece.rgb.begin() + 3 * y * rect[0], 3 * rect[0],
                    canvas.rgb.begin() + 3 * ((rect[3] + y) * 160 + rect[2]));
      CHECK(canvas.rgb == frames[frame_of_fdat].rgb);
      ++decoded;
    }
    at += 12 + length;
  }
  CHECK(decoded == frames.size());
  CHECK_THROWS_AS(write_apng(file, {frames[0], Image{2, 2, std::vector<std::uint8_t>(12)}}, 100), std::invalid_argument);
}

TEST_CASE("DownscaleAveragesBlocks", "[render]") {
  Image image{4, 2, {0, 0, 0, 255, 255, 255, 10, 10, 10, 10, 10, 10,  //
                     0, 0, 0, 255, 255, 255, 10, 10, 10, 10, 10, 10}};
  const Image half = downscale(image, 2);
  CHECK(half.width == 2);
  CHECK(half.height == 1);
  CHECK(half.rgb == std::vector<std::uint8_t>{128, 128, 128, 10, 10, 10});
}
