// lagrain.app — the commands behind the command line, callable from tests too: the last step of
// the data flow, the only module that sees all the others.
module;
#include <array>
#include <chrono>
#include <filesystem>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>
export module lagrain.app;
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.linalg;
import lagrain.render;
import lagrain.io;

export namespace lagrain::app {

// `lagrain run`: returns the exit status (0 reached lambda_end, 1 stopped early, 2 invalid input).
// `quiet` keeps stdout and the progress line silent (errors still go to stderr).
struct RunOptions {
  bool frames = true;   // --no-frames turns them off whatever the scene says
  bool quiet = false;   // no summary line, no progress (the gallery prints its own)
  bool resume = false;  // --resume: go on from the run folder's checkpoint
  bool vtk = false;     // --vtk: also DIR/vtk/ for ParaView, whatever the scene's [output] says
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
  int rounds = 1;              // --load: rounds of `repeats` interleaved quiet and loaded runs, a ratio each
  bool factorizations = false; // --factorizations: CHOLMOD and MUMPS on 1 and on every MPI rank, time and memory per rank
  bool jammed = false;         // --jammed: the jammed generator at `counts` grains, and one step of its packing
  std::vector<int> counts;     // default 1000, 10000, 100000
  bool friction = false;       // --friction: five Riks steps with and without [contact] friction, their ratio
};

// `lagrain bench`: per-iteration timings of each linear solver, or of one whole step.
int bench(const BenchOptions& options);

// Commands other than run and bench are one process: under an MPI launcher with more than one rank
// they are refused (one line, from rank 0) and this returns 2; otherwise 0.
int one_process(const std::string& command);

// `lagrain gallery`: runs every gallery_dir/*.toml (sorted) as `run` does into work_dir/<name>/, then
// writes gallery_dir/images/<name>.png (last frame), <name>-path.png/.svg/.pdf and <name>-anim.png (APNG).
// Returns 0 if every scene reached lambda_end, 1 if any failed, 2 if there is no scene.
int gallery(const std::string& gallery_dir, const std::string& work_dir);

// `lagrain work-precision`: seconds against error of Riks (over steps and tolerances), load control
// and relax on one scene, against a tight Riks reference; writes OUT/work-precision.csv and .png/.svg/.pdf.
// Returns 0, 1 if a run failed or a file could not be written, 2 for an invalid scene.
int work_precision(const std::string& scene_file, const std::string& out_dir);

// `lagrain work-precision --sizes NXxNY ...` (wp_sizes.cpp): at each size the same shear (square packing,
// bottom clamped, top moved by `shift` and held), every method of ours over a range of its settings and
// the asked peers, each a whole process timed; every final state measured against a tight Riks
// reference under our exact model. Writes OUT/work-precision-<size>.csv and .png/.svg/.pdf per size and
// OUT/work-precision-sizes.csv/.png/.svg/.pdf (seconds to a displacement error of 1e-6 against grains).
// Returns 0, 1 if a run of ours failed or a file could not be written, 2 for invalid input.
struct WorkPrecisionOptions {
  std::vector<std::string> sizes;   // "NXxNY", e.g. 20x10 100x100 316x316
  std::vector<std::string> peers;   // any of "scipy", "yade" (missing ones are said and skipped)
  std::string out_dir = "gallery";  // CSVs and charts
  std::string work_dir = "out/work-precision";  // run folders and peers' outputs
  std::string peers_dir = "bench/peers";        // scipy_newton.py and yade_relax.py
  std::string program;              // the lagrain executable the runs are children of
  double shift = 0.5;               // the top row's displacement at lambda = 1
  double budget = 300;              // a run longer than this (seconds) ends its sweep: the rest is skipped
  double yade_seconds = 900;        // YADE stops at this wall time whatever threshold it reached
  int threads = 1;                  // threads of our runs (YADE -j the same; scipy is single-threaded)
  int repeats = 3;                  // runs under 10 s are timed this many times (median); 1 for a quick look
  bool quiet = false;               // no table on stdout
};
int work_precision_sizes(const WorkPrecisionOptions& options);

// `lagrain diagram`: the primary path and, from every simple bifurcation met, both halves of the
// new branch (recursively), each an ordinary run folder out_dir/branch-NN; out_dir/diagram.csv,
// points.csv, diagram.png/.svg/.pdf (and branch-NN-anim.png with frames). Returns 0, 1 if a branch
// failed (or a file could not be written), 2 for bad input.
struct DiagramOptions {
  bool frames = true;    // --no-frames turns them off whatever the scene says
  int max_branches = 8;  // --max-branches: branches traced at most, the primary included
  bool quiet = false;    // no summary lines, no progress
  std::string measure = "amplitude";  // --measure: amplitude, load_displacement or grain:ID:x|y|rotation
  render::Figure* figure = nullptr;   // when set, receives the figure diagram.png is drawn from (tests)
};
int diagram(const std::string& scene_file, const std::string& out_dir, const DiagramOptions& options = {});

// `lagrain sweep`: the cartesian product of the --set values over a template scene, each combination
// an ordinary run folder DIR/<name> written by a child process `program run` (one thread), `jobs`
// at a time; DIR/sweep.csv one row per finished run; DIR/sweep.png when `chart` is "Y:X".
// Returns 0 if every run reached lambda_end, 1 if one did not (or Ctrl-C), 2 for invalid input.
struct SweepOptions {
  std::string template_file;
  std::vector<std::string> sets;  // "KEY=V1,V2,..." or "KEY=A..B" (integers, inclusive)
  std::string out_dir;
  int jobs = 0;                   // runs at a time; 0: the cores this process may use
  bool resume = false;            // keep the rows of DIR/sweep.csv and run only the others
  std::string chart;              // "Y:X": a sweep.csv result column against a --set key
  std::string program;            // the lagrain executable the runs are children of
  bool quiet = false;             // no progress line and no summary line
};
int sweep(const SweepOptions& options);

// `lagrain fit`: the default constants `params` (of a, b, c) that make the scene's reaction at the
// target's lambdas match its reactions in least squares (Ceres, exact Jacobian from model_curve),
// started from the scene's values. Writes DIR/fit.csv (one row per iteration), DIR/fit.txt (fitted
// values, standard errors, the solver's report) and DIR/fit.png (measured against fitted).
// Returns 0 when the solver converged, 1 if not (or a file could not be written), 2 for invalid input.
struct FitOptions {
  std::string scene_file;
  std::string target_file;             // CSV with columns lambda and reaction (a header names them)
  std::vector<std::string> params{"a", "b", "c"};  // any of a, b, c and amplitude (of the scatter)
  std::string out_dir;
  int max_iterations = 100;            // Levenberg-Marquardt iterations at most
  bool quiet = false;                  // no summary line on stdout
};
int fit(const FitOptions& options);

// The scene's reaction at each of `lambdas` with the constants params[j] = values[j], and its exact
// derivatives jacobian[i][j] = dR(lambda_i)/dp_j: each an equilibrium at exactly lambda_i (Newton
// from the traced path's states around it), then the tangent system at it (see fit_curve.cpp).
struct ModelCurve {
  bool ok = false;
  std::string message;                          // why not, when !ok
  std::vector<double> reaction;                 // per lambda
  std::vector<std::vector<double>> jacobian;    // per lambda, per parameter
  std::vector<double> path_lambda, path_reaction;  // every step of the traced path
  std::string path_message;                     // the trace's one-line summary
};
ModelCurve model_curve(const scene::Scene& scene, const std::vector<std::string>& params,
                       const std::vector<double>& values, const std::vector<double>& lambdas);
// The scene with its default constants params[j] set to values[j], and the scene's values of them
// (both throw InvalidInput for a name other than a, b, c and amplitude, the [interactions.scatter]
// amplitude, or for amplitude when nothing is scattered).
scene::Scene with_constants(scene::Scene scene, const std::vector<std::string>& params, const std::vector<double>& values);
std::vector<double> constants_of(scene::Scene scene, const std::vector<std::string>& params);

}  // namespace lagrain::app

namespace lagrain::app {
// The benchmarks' stopwatch: seconds on the steady clock since t0 (app.cpp; not exported).
double since(std::chrono::steady_clock::time_point t0);
}  // namespace lagrain::app

namespace lagrain::app {

// sweep_results.cpp: the result columns of sweep.csv (after run and the parameters), the cells of one
// finished run read back from its folder (child exit status, wall seconds), and the chart.
extern const std::vector<std::string> sweep_columns;
std::vector<std::string> sweep_results(const std::filesystem::path& dir, int status, double seconds);
struct SweepPoint {
  std::string curve;  // legend: the other parameters' values
  double x = 0;
  std::string y;      // the sweep.csv cell (empty: no value)
};
void sweep_chart(const std::filesystem::path& file, const std::string& title, const std::string& xlabel,
                 const std::string& ylabel, const std::vector<SweepPoint>& points);
// Cells of a CSV line (a trailing separator gives a last empty cell).
std::vector<std::string> split_cells(const std::string& line, char sep);

// Input the user must fix (a bad --set, --chart, --target, ...): reported as one line, exit 2.
struct InvalidInput : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// wp_runs.cpp: a child process (argv[0] the program), stdout and stderr into `log`, OMP threads set;
// its exit status (128 + signal when killed) and wall seconds from before the fork to its end.
struct ProcessResult {
  int status = 0;
  double seconds = 0;
  double started_epoch = 0;  // system clock at the fork, seconds since 1970 (for a peer's own timestamps)
};
// The benchmarks' shear as a scene file's text: an nx x ny square membrane, bottom row clamped, top
// row moved by `shift` (times lambda) and held, no frames; `path_keys` the [path] table's lines.
std::string shear_scene(const std::string& title, int nx, int ny, double shift, const std::string& path_keys);
// argv[0] found on PATH; threads > 0 sets every thread count the child could read, 0 leaves them.
ProcessResult run_process(const std::vector<std::string>& argv, const std::filesystem::path& log, int threads);
// A state file (grain,x,y,rotation) of `model` measured under our exact model at lambda against a
// reference state: displacement error max_k |g_k - g_k^ref| / max_k |g_k^ref - G_k|, rotation error
// max |alpha - alpha_ref|, reaction error |R - R_ref| / |R_ref| (R from the state), relative residual.
struct StateError {
  double displacement = 0, rotation = 0, reaction = 0, residual = 0, reaction_value = 0;
  int contacts = 0;  // active contacts at the state
};
std::vector<double> read_unknowns(const std::filesystem::path& state_csv, const assembly::Model& model);
StateError state_error(const assembly::Model& model, const std::vector<double>& u, double lambda,
                       const std::vector<double>& u_ref, double reaction_ref);

// One timed run of a work-precision sweep: whose, at which setting, its seconds (whole process, median
// of 3 when under 10 s), the state file it ended at (lambda = 1) and its iterations (NaN: not known).
struct TimedRun {
  std::string method;
  double setting = 0, seconds = 0, iterations = 0;
  std::filesystem::path state;
};
// The median of three whole-process runs when the first takes under this, one run otherwise.
inline constexpr double repeat_below_seconds = 10;
// wp_peers.cpp: "" when the peer can run, else the line that says what is missing and how to install it.
std::string peer_missing(const std::string& peer, const WorkPrecisionOptions& options);
// The scipy Newton of bench/peers over tolerances 1e-2 ... 1e-10 at `lambdas`, on the model of run folder
// `model_run`; stops a sweep after a run over options.budget seconds.
std::vector<TimedRun> run_scipy(const WorkPrecisionOptions& options, const std::filesystem::path& model_run,
                                const std::filesystem::path& work, const std::vector<double>& lambdas);
// YADE's damped dynamics, one process per repetition; a TimedRun per unbalanced-force threshold reached.
std::vector<TimedRun> run_yade(const WorkPrecisionOptions& options, const std::filesystem::path& model_run,
                               const std::filesystem::path& work);

// "lagrain: WHAT" on stderr: the one line of a failure.
void error_line(const std::string& what);
// Takes `lock` on the folder a command writes (creating it): 0, or after its one line the exit
// status, 2 when another command holds the folder (nothing in it touched), 1 when it cannot be made.
int lock_folder(const std::filesystem::path& dir, io::FolderLock& lock);
// Reads the scene and builds its model; on any failure prints its one line and returns false (exit 2).
bool load(const std::string& scene_file, scene::Scene& sc, assembly::Model& model);

// The benchmark membrane: side x side square packing, bottom clamped, top moved sideways by side / 10.
scene::Scene sheared(int side);
// `lagrain bench --load` (load.cpp): one static state, quiet and beside two busy loops, interleaved.
int bench_load(const BenchOptions& options, const linalg::Threads& threads);
// `lagrain bench --factorizations` (bench_factor.cpp): one factorisation per solver and size, per rank.
int bench_factorizations(const BenchOptions& options);
// `lagrain bench --jammed` (bench_jammed.cpp): generator time, packing fraction and contacts, one step.
int bench_jammed(const std::vector<int>& counts);
// `lagrain bench --friction` (bench_friction.cpp): five Riks steps with friction 0 and 0.5, medians, ratio.
int bench_friction(const std::vector<int>& sides, int repeats);
// The benchmark's jammed membrane: `count` grains, bonded within 1e-3, bottom clamped, top moved by 1.
scene::Scene jammed_shear(int count);

// A command under MPI (ranks.cpp): with more than one rank, rank 0 runs `command` once every rank has
// the same scene text (empty: none to compare) and the others serve its factorisations; each returns
// rank 0's exit status (2 when the ranks disagree, or when this build has no MPI).
int on_ranks(const std::string& scene_file, const std::function<int()>& command);

// What the pictures of a run need of each step.
struct Snapshot {
  int step = 0;
  double lambda = 0, reaction = 0, load_displacement = 0, stretch = 0, bend = 0, slide = 0;
  int negative_eigenvalues = 0;
  continuation::Event event = continuation::Event::none;
  std::vector<int> broken;  // pairs that failed into this step
  std::vector<double> u;
  double contact = 0;       // contact energy (issue 11)
  std::vector<std::array<int, 2>> slipping;  // friction: contacts (i < j, sorted) at the Coulomb bound
};

// `bench`'s last line: median seconds to draw (with readback) and to write a frame of about `grains` grains.
void bench_frames(int grains, int width, int height, int repeats);

// The path chart's projection of a step: reaction against lambda under prescribed motion (moves),
// lambda against the load's displacement f.u under pure loads.
using Projection = std::function<std::array<double, 2>(const Snapshot&)>;
struct PathAxes {
  bool moves = false;
  std::string xlabel, ylabel;
  Projection xy;
};
PathAxes path_axes(const assembly::Model& model);
// A run's curves on a chart: each segment in the series of its far end's stability (stable, unstable),
// the other series broken there (NaN); limit points and bifurcations as points.
struct PathSeries {
  render::Series stable, unstable, limits, bifurcations;
};
void add_path(const std::vector<Snapshot>& steps, const Projection& xy, PathSeries& series);

// An animated PNG of a run's frames (at most 40, evenly spread, at half size; a third, then fewer
// frames, when it would pass 1.5 MB); what it holds.
struct Animation {
  std::size_t frames = 0;
  int factor = 0;  // downscaling
};
Animation write_animation(const std::vector<std::filesystem::path>& frames, const std::filesystem::path& file);

// Frames (when asked), path.* and energy.* (PNG, SVG, PDF) of a run: camera and colour scale fixed over all steps.
void draw_run(const std::filesystem::path& dir, const scene::Scene& scene, const assembly::Model& model,
              const std::vector<Snapshot>& steps, bool frames, bool progress);

}  // namespace lagrain::app
