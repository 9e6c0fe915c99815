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

export namespace lagrain::app {

// `lagrain run`: returns the exit status (0 reached lambda_end, 1 stopped early, 2 invalid input).
int run(const std::string& scene_file, const std::string& out_dir, bool no_frames);

// `lagrain bench`: prints per-iteration timings of square membranes with the given side lengths.
int bench(std::vector<int> sides, int repeats);

// `lagrain work-precision`: seconds against error of Riks (over steps and tolerances), load control
// and relax on one scene, against a tight Riks reference; writes OUT/work-precision.csv and .png.
// Returns 0, 1 if a run failed or a file could not be written, 2 for an invalid scene.
int work_precision(const std::string& scene_file, const std::string& out_dir);

}  // namespace lagrain::app

namespace lagrain::app {

// "lagrain: WHAT" on stderr: the one line of a failure.
void error_line(const std::string& what);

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
