// lagrain.render:files — image files: PNG through libpng, APNG assembled here (libpng has no APNG
// writer), every file written to a temporary name and renamed.
module;
#include <png.h>
#include <zlib.h>
#include <algorithm>
#include <array>
#include <cerrno>
#include <csetjmp>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>
#include <fmt/format.h>
module lagrain.render:files;
import lagrain.io;
import lagrain.render;
import :canvas;

namespace lagrain::render {

// A killed run never leaves a torn file: lagrain.io's one atomic writer (FILE.tmp, then rename).
void write_atomically(const std::filesystem::path& file, const std::vector<std::uint8_t>& bytes) {
  io::write_atomic(file, {reinterpret_cast<const char*>(bytes.data()), bytes.size()});
}


namespace {

void append_u32(std::vector<std::uint8_t>& out, std::uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) out.push_back(std::uint8_t(v >> shift));
}

void append_chunk(std::vector<std::uint8_t>& png, const char (&type)[5], const std::vector<std::uint8_t>& data) {
  append_u32(png, std::uint32_t(data.size()));
  const std::size_t start = png.size();
  png.insert(png.end(), type, type + 4);
  png.insert(png.end(), data.begin(), data.end());
  append_u32(png, std::uint32_t(crc32(0, png.data() + start, uInt(png.size() - start))));
}

// libpng reports errors by longjmp: the message is kept here, in storage without destructors.
struct PngError {
  char message[256] = "";
};

void on_png_error(png_structp png, png_const_charp message) {
  std::snprintf(static_cast<PngError*>(png_get_error_ptr(png))->message, sizeof(PngError::message), "%s", message);
  png_longjmp(png, 1);
}
void on_png_warning(png_structp, png_const_charp) {}
void on_png_write(png_structp png, png_bytep data, png_size_t size) {
  auto* out = static_cast<std::vector<std::uint8_t>*>(png_get_io_ptr(png));
  out->insert(out->end(), data, data + size);
}
void on_png_flush(png_structp) {}

// PNG bytes of an RGB8 image; an empty result and `error` set when libpng fails.
std::vector<std::uint8_t> encode_png(const Image& image, PngError& error) {
  std::vector<std::uint8_t> bytes;
  std::vector<png_bytep> rows(std::size_t(image.height));
  for (int y = 0; y < image.height; ++y)
    rows[y] = const_cast<png_bytep>(&image.rgb[std::size_t(y) * image.width * 3]);
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &error, on_png_error, on_png_warning);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!info) {
    png_destroy_write_struct(&png, nullptr);
    std::snprintf(error.message, sizeof error.message, "out of memory");
    return {};
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    bytes.clear();
    return bytes;
  }
  png_set_write_fn(png, &bytes, on_png_write, on_png_flush);
  png_set_compression_level(png, 3);            // frames are many: speed over the last few percent
  png_set_filter(png, 0, PNG_FILTER_NONE);      // flat-shaded frames: smaller and twice as fast as SUB|UP
  png_set_IHDR(png, info, png_uint_32(image.width), png_uint_32(image.height), 8, PNG_COLOR_TYPE_RGB,
               PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  png_write_image(png, rows.data());
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return bytes;
}

int paeth(int a, int b, int c) {
  const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
  return pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
}

// PNG scanlines of `region`, unfiltered or each with the filter that minimises the sum of
// |residual| (the usual heuristic), ready for zlib.
std::vector<std::uint8_t> filtered_scanlines(const Image& image, Box region, bool adaptive) {
  const std::size_t row_bytes = std::size_t(region.width()) * 3;
  std::vector<std::uint8_t> out, zero(row_bytes, 0);
  out.reserve((row_bytes + 1) * region.height());
  std::array<std::vector<std::uint8_t>, 5> candidate;
  for (auto& c : candidate) c.resize(row_bytes);
  for (int y = region.y0; y < region.y1; ++y) {
    const std::uint8_t* cur = &image.rgb[(std::size_t(y) * image.width + region.x0) * 3];
    const std::uint8_t* up = y > region.y0 ? cur - std::size_t(image.width) * 3 : zero.data();
    long best_sum = -1;
    int best = 0;
    for (int f = 0; f < (adaptive ? 5 : 1); ++f) {
      long sum = 0;
      for (std::size_t i = 0; i < row_bytes; ++i) {
        const int a = i >= 3 ? cur[i - 3] : 0, b = up[i], c = i >= 3 ? up[i - 3] : 0;
        const int predictor = f == 0 ? 0 : f == 1 ? a : f == 2 ? b : f == 3 ? (a + b) / 2 : paeth(a, b, c);
        const std::uint8_t residual = std::uint8_t(cur[i] - predictor);
        candidate[f][i] = residual;
        sum += std::abs(int(std::int8_t(residual)));
      }
      if (best_sum < 0 || sum < best_sum) best_sum = sum, best = f;
    }
    out.push_back(std::uint8_t(best));
    out.insert(out.end(), candidate[best].begin(), candidate[best].end());
  }
  return out;
}

std::vector<std::uint8_t> deflate_bytes(const std::vector<std::uint8_t>& data) {
  uLongf size = compressBound(uLong(data.size()));
  std::vector<std::uint8_t> out(size);
  // Level 6: level 9 saves ~2.5% on rendered frames at six times the time.
  if (compress2(out.data(), &size, data.data(), uLong(data.size()), 6) != Z_OK)
    throw std::runtime_error("write_apng: zlib compression failed");
  out.resize(size);
  return out;
}

// The smallest rectangle holding every pixel that differs between two images of one size
// (one pixel if none does: APNG frames cannot be empty).
Box changed_region(const Image& before, const Image& after) {
  Box box{after.width, after.height, 0, 0};
  for (int y = 0; y < after.height; ++y)
    for (int x = 0; x < after.width; ++x) {
      const std::size_t i = (std::size_t(y) * after.width + x) * 3;
      if (std::equal(&after.rgb[i], &after.rgb[i] + 3, &before.rgb[i])) continue;
      box.x0 = std::min(box.x0, x), box.y0 = std::min(box.y0, y);
      box.x1 = std::max(box.x1, x + 1), box.y1 = std::max(box.y1, y + 1);
    }
  return box.x1 > box.x0 ? box : Box{0, 0, 1, 1};
}

}  // namespace

void write_png(const std::filesystem::path& file, const Image& image) {
  check_image(image, "write_png");
  PngError error;
  const std::vector<std::uint8_t> bytes = encode_png(image, error);
  if (bytes.empty()) throw std::runtime_error(fmt::format("cannot write {}: libpng: {}", file.string(), error.message));
  write_atomically(file, bytes);
}

Image read_png(const std::filesystem::path& file) {
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&png, file.c_str()))
    throw std::runtime_error(fmt::format("cannot read {}: {}", file.string(), png.message));
  png.format = PNG_FORMAT_RGB;
  Image image{int(png.width), int(png.height), std::vector<std::uint8_t>(PNG_IMAGE_SIZE(png))};
  if (!png_image_finish_read(&png, nullptr, image.rgb.data(), 0, nullptr)) {
    const std::string message = png.message;
    png_image_free(&png);
    throw std::runtime_error(fmt::format("cannot read {}: {}", file.string(), message));
  }
  return image;
}

void write_apng(const std::filesystem::path& file, const std::vector<Image>& frames, int delay_ms) {
  if (frames.empty()) throw std::invalid_argument(fmt::format("write_apng {}: no frames", file.string()));
  const Image& first = frames.front();
  for (const Image& f : frames) {
    check_image(f, "write_apng");
    if (f.width != first.width || f.height != first.height)
      throw std::invalid_argument(fmt::format("write_apng {}: frames of {}x{} and {}x{} pixels", file.string(),
                                              first.width, first.height, f.width, f.height));
  }
  std::vector<std::uint8_t> png = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'}, data;
  append_u32(data, std::uint32_t(first.width));
  append_u32(data, std::uint32_t(first.height));
  data.insert(data.end(), {8, 2, 0, 0, 0});  // 8-bit RGB, deflate, adaptive filters, no interlace
  append_chunk(png, "IHDR", data);
  data.clear();
  append_u32(data, std::uint32_t(frames.size()));
  append_u32(data, 0);  // loop for ever
  append_chunk(png, "acTL", data);
  std::uint32_t sequence = 0;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    // After the first frame only the changed rectangle is stored; the rest stays on the canvas.
    const Box region = i == 0 ? Box{0, 0, first.width, first.height} : changed_region(frames[i - 1], frames[i]);
    data.clear();
    append_u32(data, sequence++);
    append_u32(data, std::uint32_t(region.width()));
    append_u32(data, std::uint32_t(region.height()));
    append_u32(data, std::uint32_t(region.x0));
    append_u32(data, std::uint32_t(region.y0));
    const int delay = std::clamp(delay_ms, 0, 65535);
    data.insert(data.end(), {std::uint8_t(delay >> 8), std::uint8_t(delay), 0x03, 0xe8});  // delay / 1000 s
    data.insert(data.end(), {0, 0});  // dispose: none; blend: source
    append_chunk(png, "fcTL", data);
    // Flat-shaded frames often compress best unfiltered, photographic ones filtered: keep the smaller.
    std::vector<std::uint8_t> compressed = deflate_bytes(filtered_scanlines(frames[i], region, false));
    if (std::vector<std::uint8_t> filtered = deflate_bytes(filtered_scanlines(frames[i], region, true));
        filtered.size() < compressed.size())
      compressed = std::move(filtered);
    if (i == 0) {
      append_chunk(png, "IDAT", compressed);
      continue;
    }
    data.clear();
    append_u32(data, sequence++);
    data.insert(data.end(), compressed.begin(), compressed.end());
    append_chunk(png, "fdAT", data);
  }
  append_chunk(png, "IEND", {});
  write_atomically(file, png);
}

Image downscale(const Image& image, int factor) {
  check_image(image, "downscale");
  if (factor < 1 || factor > std::min(image.width, image.height))
    throw std::invalid_argument(fmt::format("downscale: factor {} for a {}x{} image", factor, image.width, image.height));
  Image out{image.width / factor, image.height / factor, {}};
  out.rgb.resize(std::size_t(out.width) * out.height * 3);
  const int area = factor * factor;
  for (int y = 0; y < out.height; ++y)
    for (int x = 0; x < out.width; ++x)
      for (int c = 0; c < 3; ++c) {
        int sum = 0;
        for (int dy = 0; dy < factor; ++dy)
          for (int dx = 0; dx < factor; ++dx)
            sum += image.rgb[(std::size_t(y * factor + dy) * image.width + x * factor + dx) * 3 + c];
        out.rgb[(std::size_t(y) * out.width + x) * 3 + c] = std::uint8_t((sum + area / 2) / area);
      }
  return out;
}

}  // namespace lagrain::render
