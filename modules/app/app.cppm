// lagrain.app — the commands behind the command line, callable from tests too: the last step of
// the data flow, the only module that sees all the others.
module;
#include <string>
#include <vector>
export module lagrain.app;

export namespace lagrain::app {

// `lagrain run`: returns the exit status (0 reached lambda_end, 1 stopped early, 2 invalid input).
int run(const std::string& scene_file, const std::string& out_dir, bool no_frames);

// `lagrain bench`: prints per-iteration timings of square membranes with the given side lengths.
int bench(std::vector<int> sides, int repeats);

}  // namespace lagrain::app
