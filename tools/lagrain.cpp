// lagrain — the command line.
//   lagrain run SCENE.toml --out DIR [--no-frames] [--vtk] [--threads N]   trace the equilibrium path, write DIR
//   lagrain bench [--step | --load | --factorizations] [--threads N]   timings per Newton iteration (see docs/performance.md)
//   mpirun -n N lagrain run ...                      the path on rank 0, MUMPS's factorisation on all N
//   lagrain gallery [--dir gallery] [--work out/gallery]   run every gallery scene, write gallery/images
//   lagrain work-precision [--scene S] [--out DIR]    seconds against error of each method
//   lagrain work-precision --sizes 20x10 100x100 [--peers scipy,yade] [--out DIR]   at sizes, with peers
//   lagrain diagram SCENE.toml --out DIR [--no-frames] [--max-branches N] [--measure M]   the whole diagram
//   lagrain sweep TEMPLATE --set KEY=V1,V2 ... --out DIR [--jobs N] [--resume] [--chart Y:X]
//   lagrain fit SCENE --target CURVE.csv --params a,b,c --out DIR   constants fitted to a curve
//   lagrain keys [--markdown]                        every scene key: type, default, meaning, allowed values
//   lagrain --version                                the version, and the commit it was built from
// Exit status: 0 path reached lambda_end; 1 the solve stopped early (converged steps kept);
// 2 invalid scene or command line (nothing written).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <filesystem>
#include <string>
#include "version.h"  // generated at every build (cmake/version.cmake)
import lagrain.app;
import lagrain.scene;

using namespace lagrain;

int main(int argc, char** argv) {
  // 1. Parse the command line.
  CLI::App cli{"lagrain: equilibrium paths of cohesive granular membranes (rigid rotating discs)"};
  cli.require_subcommand(1);
  cli.set_version_flag("--version", std::string("lagrain ") + LAGRAIN_VERSION +
                                        (*LAGRAIN_COMMIT ? std::string(" (commit ") + LAGRAIN_COMMIT + ")" : ""));
  // One line, like every other error of this program (CLI11 would add a second one).
  cli.failure_message([](const CLI::App*, const CLI::Error& e) {
    return "lagrain: " + std::string(e.what()) + " (see lagrain --help)\n";
  });
  auto* run = cli.add_subcommand("run", "trace the equilibrium path of a scene and write the run folder");
  std::string scene_file, out_dir;
  bool no_frames = false;
  run->add_option("scene", scene_file, "scene file (TOML)")->required();
  run->add_option("--out", out_dir, "run folder to write")->required();
  run->add_flag("--no-frames", no_frames, "do not render PNG frames");
  bool resume = false, vtk = false;
  run->add_flag("--resume", resume, "go on from the last checkpoint in --out (after a kill or Ctrl-C)");
  run->add_flag("--vtk", vtk, "also write DIR/vtk/ (VTK PolyData per step and .pvd collections, for ParaView)");
  int run_threads = 0;
  run->add_option("--threads", run_threads, "threads of every parallel part (default: the scene's [path] threads, "
                  "else the cores available)")->check(CLI::Range(1, 4096));
  auto* bench = cli.add_subcommand("bench", "time assembly, factorisation and solve per Newton iteration");
  app::BenchOptions bench_options;
  bench->add_option("--sizes", bench_options.sides, "square membranes of these side lengths (default 10 100 316)");
  bench->add_option("--repeats", bench_options.repeats, "iterations timed per size (median reported)");
  bench->add_flag("--step", bench_options.step, "time one whole Riks step instead (e.g. --sizes 1000 for 10^6 grains)");
  bench->add_flag("--load", bench_options.load, "time one static state, `lagrain run` as a whole process, quiet and "
                  "beside two busy Python loops instead (default sizes 100 316, 3 repeats a round)");
  bench->add_option("--rounds", bench_options.rounds, "with --load: rounds, a median ratio each (default 1)")
      ->check(CLI::Range(1, 1000));
  bench->add_flag("--factorizations", bench_options.factorizations, "time and memory per MPI rank of one factorisation "
                  "by CHOLMOD (rank 0), MUMPS on rank 0 alone and MUMPS on every rank (default sizes 316 1000, 3 repeats; "
                  "under mpirun -n N)");
  bench->add_flag("--jammed", bench_options.jammed, "time the jammed generator and one step of its packing instead");
  bench->add_flag("--friction", bench_options.friction, "time five Riks steps of a shear without failure with "
                  "[contact] friction 0 and 0.5 instead (default size 100, 5 rounds), and their ratio");
  bench->add_option("--counts", bench_options.counts, "with --jammed: grains of each packing (default 1000 10000 100000)");
  bench->add_option("--threads", bench_options.threads, "threads of every parallel part (default: the cores available)")
      ->check(CLI::Range(1, 4096));
  auto* gallery = cli.add_subcommand("gallery", "run every gallery scene and write its pictures into gallery/images");
  std::string gallery_dir = "gallery", work_dir = "out/gallery";
  gallery->add_option("--dir", gallery_dir, "folder of the gallery scenes (*.toml); pictures go to its images/")
      ->capture_default_str();
  gallery->add_option("--work", work_dir, "where the run folders go, one per scene")->capture_default_str();
  auto* wp = cli.add_subcommand("work-precision", "time and error of each method against a tight Riks path");
  std::string wp_scene = "gallery/shear-square.toml", wp_out = "gallery";
  wp->add_option("--scene", wp_scene, "scene file (TOML)")->capture_default_str();
  wp->add_option("--out", wp_out, "folder for work-precision.csv and work-precision.png")->capture_default_str();
  app::WorkPrecisionOptions wp_options;
  wp->add_option("--sizes", wp_options.sizes, "NXxNY shears instead of --scene: work-precision-NXxNY.csv/.png each, "
                 "and work-precision-sizes.csv/.png")->excludes("--scene");
  wp->add_option("--peers", wp_options.peers, "with --sizes: peers to run too, any of scipy, yade")->delimiter(',');
  wp->add_option("--work", wp_options.work_dir, "with --sizes: folder of the run folders and the peers' outputs")
      ->capture_default_str();
  wp->add_option("--peers-dir", wp_options.peers_dir, "with --sizes: folder of scipy_newton.py and yade_relax.py")
      ->capture_default_str();
  wp->add_option("--budget", wp_options.budget, "with --sizes: a run longer than this many seconds ends its sweep")
      ->capture_default_str()->check(CLI::PositiveNumber);
  wp->add_option("--yade-seconds", wp_options.yade_seconds, "with --sizes: YADE stops at this wall time")
      ->capture_default_str()->check(CLI::PositiveNumber);
  wp->add_option("--repeats", wp_options.repeats, "with --sizes: runs under 10 s are timed this many times (median)")
      ->capture_default_str()->check(CLI::Range(1, 100));
  wp->add_option("--threads", wp_options.threads, "with --sizes: threads of our runs and of YADE")
      ->capture_default_str()->check(CLI::Range(1, 4096));
  auto* dia = cli.add_subcommand("diagram", "trace the primary path and both halves of every new branch met");
  std::string dia_scene, dia_out;
  app::DiagramOptions dia_options;
  bool dia_no_frames = false;
  dia->add_option("scene", dia_scene, "scene file (TOML)")->required();
  dia->add_option("--out", dia_out, "folder for the branches' run folders, diagram.csv and diagram.png")->required();
  dia->add_flag("--no-frames", dia_no_frames, "do not render PNG frames");
  dia->add_option("--max-branches", dia_options.max_branches, "branches traced at most, the primary included")
      ->capture_default_str();
  dia->add_option("--measure", dia_options.measure, "what diagram.png plots lambda against: amplitude (along the first "
                  "bifurcation's critical mode), load_displacement or grain:ID:x|y|rotation")->capture_default_str();
  auto* sweep = cli.add_subcommand("sweep", "run a template scene over the cartesian product of parameter values");
  app::SweepOptions sweep_options;
  sweep->add_option("template", sweep_options.template_file, "template scene file (TOML)")->required();
  sweep->add_option("--set", sweep_options.sets, "KEY=V1,V2,... or KEY=A..B (integers); repeat for more keys")
      ->required()->allow_extra_args(false);
  sweep->add_option("--out", sweep_options.out_dir, "folder of the runs and of sweep.csv")->required();
  sweep->add_option("--jobs", sweep_options.jobs, "runs at a time (default: the cores available)")
      ->check(CLI::NonNegativeNumber);
  sweep->add_flag("--resume", sweep_options.resume, "keep the runs of DIR/sweep.csv and run only the others");
  sweep->add_option("--chart", sweep_options.chart, "Y:X, a sweep.csv column against a --set key, into DIR/sweep.png");
  auto* fit = cli.add_subcommand("fit", "fit default constants to a measured reaction curve (least squares)");
  app::FitOptions fit_options;
  fit->add_option("scene", fit_options.scene_file, "scene file (TOML); its constants are the starting values")->required();
  fit->add_option("--target", fit_options.target_file, "CSV lambda,reaction (a header naming the columns is allowed)")
      ->required();
  fit->add_option("--params", fit_options.params, "constants to fit: any of a, b, c and amplitude (of [interactions.scatter])")->delimiter(',')->capture_default_str();
  fit->add_option("--out", fit_options.out_dir, "folder for fit.csv, fit.txt and fit.png")->required();
  fit->add_option("--max-iterations", fit_options.max_iterations, "Levenberg-Marquardt iterations at most")
      ->capture_default_str()->check(CLI::PositiveNumber);
  auto* keys = cli.add_subcommand("keys", "print every scene key: its table, type, default, meaning and allowed values");
  bool keys_markdown = false;
  keys->add_flag("--markdown", keys_markdown, "as one Markdown table (the one docs/keys.md holds)");
  try {
    cli.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return cli.exit(e) == 0 ? 0 : 2;
  }
  if (*keys) {
    std::fputs(scene::keys_text(keys_markdown).c_str(), stdout);
    return 0;
  }
  if (!*run && !*bench)
    if (const int refused = app::one_process(cli.get_subcommands().front()->get_name())) return refused;
  if (*bench && bench_options.load && bench->count("--repeats") == 0) bench_options.repeats = 3;
  if (*bench && bench_options.factorizations && bench->count("--repeats") == 0) bench_options.repeats = 3;
  if (*bench && bench_options.factorizations && bench->count("--sizes") == 0) bench_options.sides = {316, 1000};
  if (*bench) return app::bench(bench_options);
  if (*gallery) return app::gallery(gallery_dir, work_dir);
  if (*wp && !wp_options.sizes.empty()) {
    wp_options.out_dir = wp_out;
    std::error_code ec;  // the runs are children of this very program
    wp_options.program = std::filesystem::read_symlink("/proc/self/exe", ec).string();
    if (ec) wp_options.program = argv[0];
    // Outside the source tree, an installed lagrain's peers are beside it (cmake --install).
    const auto installed = std::filesystem::path(wp_options.program).parent_path() / "../share/lagrain/peers";
    if (wp->count("--peers-dir") == 0 && !std::filesystem::exists(wp_options.peers_dir, ec) &&
        std::filesystem::exists(installed, ec))
      wp_options.peers_dir = installed.lexically_normal().string();
    return app::work_precision_sizes(wp_options);
  }
  if (*wp && !wp_options.peers.empty()) {
    std::fprintf(stderr, "lagrain: --peers needs --sizes (see lagrain --help)\n");
    return 2;
  }
  if (*wp) return app::work_precision(wp_scene, wp_out);
  if (*dia) {
    dia_options.frames = !dia_no_frames;
    return app::diagram(dia_scene, dia_out, dia_options);
  }
  if (*sweep) {
    std::error_code ec;  // the runs are children of this very program
    sweep_options.program = std::filesystem::read_symlink("/proc/self/exe", ec).string();
    if (ec) sweep_options.program = argv[0];
    return app::sweep(sweep_options);
  }
  if (*fit) return app::fit(fit_options);
  return app::run(scene_file, out_dir, {.frames = !no_frames, .resume = resume, .vtk = vtk, .threads = run_threads});
}
