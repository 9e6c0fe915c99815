// `lagrain gallery`: every gallery scene run as `lagrain run` does, and its pictures collected in
// gallery/images for the gallery's README (a still, the path chart and a small animation).
module;
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.io;
import lagrain.output;
import lagrain.render;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

constexpr int kMaxAnimationFrames = 40;
constexpr int kDelayMs = 80;
constexpr std::uintmax_t kAnimationBudget = 1536 * 1024;  // bytes: a README page should stay light

// At most `count` indices of [0, n), evenly spread, first and last included: a fixed choice, so
// the animation is the same every time.
std::vector<std::size_t> spread(std::size_t n, std::size_t count) {
  std::vector<std::size_t> picked;
  if (n <= count) {
    for (std::size_t k = 0; k < n; ++k) picked.push_back(k);
    return picked;
  }
  for (std::size_t k = 0; k < count; ++k) picked.push_back((k * (n - 1) + (count - 1) / 2) / (count - 1));
  return picked;
}

// Byte copy through the one atomic writer, so that an interrupted gallery never leaves a torn picture.
void copy_atomically(const fs::path& from, const fs::path& to) { io::write_atomic(to, io::read_all(from)); }

std::string kilobytes(const fs::path& file) { return fmt::format("{:.0f} kB", fs::file_size(file) / 1024.0); }

}  // namespace

int gallery(const std::string& gallery_dir, const std::string& work_dir) {
  std::vector<fs::path> scenes;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(gallery_dir, ec))
    if (entry.is_regular_file() && entry.path().extension() == ".toml") scenes.push_back(entry.path());
  if (ec || scenes.empty()) {
    std::fprintf(stderr, "lagrain: no scene (*.toml) in %s\n", gallery_dir.c_str());
    return 2;
  }
  std::sort(scenes.begin(), scenes.end());
  const fs::path images = fs::path(gallery_dir) / "images";

  int failed = 0;
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  for (const auto& scene : scenes) {
    const std::string name = scene.stem().string();
    const fs::path out = fs::path(work_dir) / name;
    const auto t0 = Clock::now();
    const int status = run(scene.string(), out.string(), {.quiet = true});
    if (status != 0) {
      std::printf("%-22s FAILED (exit %d; the reason is above), no pictures written\n", name.c_str(), status);
      std::fflush(stdout);
      ++failed;
      continue;
    }
    try {
      const std::vector<output::PathRow> steps = output::read_path(out / "path.csv");
      std::vector<fs::path> frames;
      for (const auto& s : steps) frames.push_back(out / "frames" / (output::step_name(s.step) + ".png"));
      if (frames.empty() || !fs::exists(frames.back()))
        throw std::runtime_error(fmt::format("{}: no frames (does the scene set [render] frames = false?)", out.string()));
      fs::create_directories(images);
      const fs::path still = images / (name + ".png"), chart = images / (name + "-path.png"),
                     anim = images / (name + "-anim.png");
      copy_atomically(frames.back(), still);
      for (const char* format : {".png", ".svg", ".pdf"})  // the path chart in each of its formats
        copy_atomically(fs::path(out / "path").replace_extension(format), fs::path(chart).replace_extension(format));
      // Half size first; membranes that change everywhere every frame get a third, then fewer frames.
      const auto picked = spread(frames.size(), kMaxAnimationFrames);
      std::vector<render::Image> full;
      for (std::size_t k : picked) full.push_back(render::read_png(frames[k]));
      int factor = 2;
      std::size_t count = full.size();
      for (;;) {
        std::vector<render::Image> pictures;
        for (std::size_t k : spread(full.size(), count)) pictures.push_back(render::downscale(full[k], factor));
        render::write_apng(anim, pictures, kDelayMs);
        const std::uintmax_t bytes = fs::file_size(anim);
        if (bytes <= kAnimationBudget || count <= 2) break;
        if (factor == 2) factor = 3;
        else count = std::max<std::size_t>(2, std::size_t(0.95 * double(count) * double(kAnimationBudget) / double(bytes)));
      }
      const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
      std::printf("%-22s %4zu steps %6.1f s   %s, %s, %s (%zu frames at 1/%d size, %s)\n", name.c_str(),
                  steps.size() - 1, seconds, still.c_str(), chart.filename().c_str(), anim.filename().c_str(),
                  count, factor, kilobytes(anim).c_str());
      std::fflush(stdout);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "lagrain: %s\n", e.what());
      std::printf("%-22s FAILED writing its pictures\n", name.c_str());
      ++failed;
    }
  }
  std::printf("gallery: %zu scenes, %d failed, %.1f s\n", scenes.size(), failed,
              std::chrono::duration<double>(Clock::now() - start).count());
  // The work-precision chart of the shear scene belongs to the gallery too; its seconds are
  // measured, so of everything here only they differ from one run to the next.
  const fs::path shear = fs::path(gallery_dir) / "shear-square.toml";
  if (fs::exists(shear) && work_precision(shear.string(), gallery_dir) != 0) ++failed;
  return failed ? 1 : 0;
}

}  // namespace lagrain::app
