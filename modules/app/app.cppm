// lagrain.app — the commands behind the command line, callable from tests too: the last step of
// the data flow, the only module that sees all the others.
module;
#include <filesystem>
#include <string>
#include <vector>
export module lagrain.app;
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.linalg;

export namespace lagrain::app {

// `lagrain run`: returns the exit status (0 reached lambda_end, 1 stopped early, 2 invalid input).
// `quiet` keeps stdout and the progress line silent (errors still go to stderr).
struct RunOptions {
  bool frames = true;   // --no-frames turns them off whatever the scene says
  bool quiet = false;   // no summary line, no progress (the gallery prints its own)
  bool resume = false;  // --resume: go on from the run folder's checkpoint
  int threads = 0;      // --threads: wins over the scene's [path] threads; 0: the scene's
};
int run(const std::string& scene_file, const std::string& out_dir, const RunOptions& options = {});

struct BenchOptions {
  std::vector<int> sides;      // square membranes of these side lengths (default 10, 100, 316)
  int repeats = 5;             // timed iterations per size; medians are printed
  std::vector<linalg::Backend> backends{linalg::Backend::automatic, linalg::Backend::supernodal,
                                        linalg::Backend::simplicial, linalg::Backend::eigen};
  int max_free_for_variants = 400000;  // the slower variants only up to this many unknowns
  bool step = false;           // time one whole Riks step instead of one Newton iteration
  int threads = 0;             // --threads; 0: the cores available
  bool load = false;           // --load: one static state quiet and beside two busy loops instead
};

// `lagrain bench`: per-iteration timings of each linear solver, or of one whole step.
int bench(const BenchOptions& options);

// `lagrain gallery`: runs every gallery_dir/*.toml (sorted) as `run` does into work_dir/<name>/, then
// writes gallery_dir/images/<name>.png (last frame), <name>-path.png and <name>-anim.png (APNG).
// Returns 0 if every scene reached lambda_end, 1 if any failed, 2 if there is no scene.
int gallery(const std::string& gallery_dir, const std::string& work_dir);

// `lagrain work-precision`: seconds against error of Riks (over steps and tolerances), load control
// and relax on one scene, against a tight Riks reference; writes OUT/work-precision.csv and .png.
// Returns 0, 1 if a run failed or a file could not be written, 2 for an invalid scene.
int work_precision(const std::string& scene_file, const std::string& out_dir);

// `lagrain diagram`: the primary path and, from every simple bifurcation met, both halves of the
// new branch (recursively), each an ordinary run folder out_dir/branch-NN; out_dir/diagram.csv and
// diagram.png. Returns 0, 1 if a branch failed (or a file could not be written), 2 for bad input.
struct DiagramOptions {
  bool frames = true;    // --no-frames turns them off whatever the scene says
  int max_branches = 8;  // --max-branches: branches traced at most, the primary included
  bool quiet = false;    // no summary lines, no progress
};
int diagram(const std::string& scene_file, const std::string& out_dir, const DiagramOptions& options = {});

}  // namespace lagrain::app

namespace lagrain::app {

// "lagrain: WHAT" on stderr: the one line of a failure.
void error_line(const std::string& what);

double median(std::vector<double> v);  // the upper median; 0 when empty
// The benchmark membrane: side x side square packing, bottom clamped, top moved sideways by side / 10.
scene::Scene sheared(int side);
// `lagrain bench --load` (load.cpp): one static state, quiet and beside two busy loops, interleaved.
int bench_load(const BenchOptions& options, const linalg::Threads& threads);

// What the pictures of a run need of each step.
struct Snapshot {
  int step = 0;
  double lambda = 0, reaction = 0, load_displacement = 0, stretch = 0, bend = 0, slide = 0;
  int negative_eigenvalues = 0;
  continuation::Event event = continuation::Event::none;
  std::vector<int> broken;  // pairs that failed into this step
  std::vector<double> u;
};

// Frames (when asked), path.png and energy.png of a run: camera and colour scale fixed over all steps.
void draw_run(const std::filesystem::path& dir, const scene::Scene& scene, const assembly::Model& model,
              const std::vector<Snapshot>& steps, bool frames, bool progress);

}  // namespace lagrain::app
