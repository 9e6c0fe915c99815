// `lagrain gallery`: every gallery scene run as `lagrain run` does, and its pictures collected in
// gallery/images for the gallery's README (a still, the path chart and a small animation).
module;
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>
#include <fmt/format.h>
module lagrain.app;
import lagrain.io;
import lagrain.output;

namespace fs = std::filesystem;

namespace lagrain::app {

namespace {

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
      const Animation a = write_animation(frames, anim);
      const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
      std::printf("%-22s %4zu steps %6.1f s   %s, %s, %s (%zu frames at 1/%d size, %s)\n", name.c_str(),
                  steps.size() - 1, seconds, still.c_str(), chart.filename().c_str(), anim.filename().c_str(),
                  a.frames, a.factor, kilobytes(anim).c_str());
      std::fflush(stdout);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "lagrain: %s\n", e.what());
      std::printf("%-22s FAILED writing its pictures\n", name.c_str());
      ++failed;
    }
  }
  // The whole bifurcation diagrams of the scenes gallery_dir/diagrams.txt names (one a line; # comments).
  std::vector<std::string> diagrams;
  {
    std::istringstream lines(fs::exists(fs::path(gallery_dir) / "diagrams.txt") ? io::read_all(fs::path(gallery_dir) / "diagrams.txt") : "");
    for (std::string line; std::getline(lines, line);) {
      line = line.substr(0, line.find('#'));
      line.erase(0, line.find_first_not_of(" \t"));
      line.erase(line.find_last_not_of(" \t\r") + 1);
      if (!line.empty()) diagrams.push_back(line);
    }
  }
  for (const auto& name : diagrams) {
    const fs::path scene = fs::path(gallery_dir) / (name + ".toml"), out = fs::path(work_dir) / (name + "-diagram");
    const auto t0 = Clock::now();
    const int status = fs::exists(scene) ? diagram(scene.string(), out.string(), {.quiet = true}) : 2;
    if (status != 0) {
      std::printf("%-22s diagram FAILED (exit %d%s), no pictures written\n", name.c_str(), status,
                  fs::exists(scene) ? "; the reason is above" : ": no such scene in diagrams.txt");
      ++failed;
      continue;
    }
    try {
      fs::create_directories(images);
      const fs::path chart = images / (name + "-diagram.png");
      for (const char* format : {".png", ".svg", ".pdf"})
        copy_atomically(fs::path(out / "diagram").replace_extension(format), fs::path(chart).replace_extension(format));
      int animations = 0;
      for (int b = 0; fs::exists(out / fmt::format("branch-{:02d}-anim.png", b)); ++b, ++animations)
        copy_atomically(out / fmt::format("branch-{:02d}-anim.png", b), images / fmt::format("{}-diagram-branch-{:02d}-anim.png", name, b));
      std::printf("%-22s diagram %6.1f s   %s, %d branch animations\n", name.c_str(),
                  std::chrono::duration<double>(Clock::now() - t0).count(), chart.c_str(), animations);
      std::fflush(stdout);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "lagrain: %s\n", e.what());
      std::printf("%-22s diagram FAILED writing its pictures\n", name.c_str());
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
