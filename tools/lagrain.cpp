// lagrain — the command line.
//   lagrain run SCENE.toml --out DIR [--no-frames]   trace the equilibrium path, write DIR
//   lagrain bench                                     timings per Newton iteration (see README)
//   lagrain work-precision [--scene S] [--out DIR]    seconds against error of each method
// Exit status: 0 path reached lambda_end; 1 the solve stopped early (converged steps kept);
// 2 invalid scene or command line (nothing written).
#include <CLI/CLI.hpp>
#include <string>
import lagrain.app;

using namespace lagrain;

int main(int argc, char** argv) {
  // 1. Parse the command line.
  CLI::App cli{"lagrain: equilibrium paths of cohesive granular membranes (rigid rotating discs)"};
  cli.require_subcommand(1);
  auto* run = cli.add_subcommand("run", "trace the equilibrium path of a scene and write the run folder");
  std::string scene_file, out_dir;
  bool no_frames = false;
  run->add_option("scene", scene_file, "scene file (TOML)")->required();
  run->add_option("--out", out_dir, "run folder to write")->required();
  run->add_flag("--no-frames", no_frames, "do not render PNG frames");
  auto* bench = cli.add_subcommand("bench", "time assembly, factorisation and solve per Newton iteration");
  std::vector<int> sizes;
  int repeats = 5;
  bench->add_option("--sizes", sizes, "square membranes of these side lengths (default 10 100 316)");
  bench->add_option("--repeats", repeats, "iterations timed per size (median reported)");
  auto* wp = cli.add_subcommand("work-precision", "time and error of each method against a tight Riks path");
  std::string wp_scene = "gallery/shear-square.toml", wp_out = "gallery";
  wp->add_option("--scene", wp_scene, "scene file (TOML)")->capture_default_str();
  wp->add_option("--out", wp_out, "folder for work-precision.csv and work-precision.png")->capture_default_str();
  try {
    cli.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return cli.exit(e) == 0 ? 0 : 2;
  }
  if (*bench) return app::bench(sizes, repeats);
  if (*wp) return app::work_precision(wp_scene, wp_out);
  return app::run(scene_file, out_dir, no_frames);
}
