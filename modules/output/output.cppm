// lagrain.output — the run folder of the contract: model/, path.csv, states/, summary.txt.
// Every file is written whole to a temporary name and renamed, so a killed run never leaves a
// torn file; every double is written with 17 significant digits so it reads back exactly.
module;
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>
export module lagrain.output;
import lagrain.assembly;
import lagrain.continuation;

export namespace lagrain::output {

// Writes text to file atomically; throws std::runtime_error naming the path on any failure.
void write_atomic(const std::filesystem::path& file, const std::string& text);

// The whole file; throws std::runtime_error naming it if it cannot be read.
std::string read_all(const std::filesystem::path& file);

// 17 significant digits: reads back to the same double.
std::string number(double v);

// "step-00012" and friends.
std::string step_name(int step);

class RunWriter {
 public:
  // Creates dir (and its model/, states/), removes states and frames of an earlier run there,
  // and writes model/*.csv. Throws std::runtime_error naming the path on failure.
  RunWriter(const std::filesystem::path& dir, const assembly::Model& model, const std::string& scene_text);
  // Takes up an earlier run in dir at step `from`: its path.csv and broken.csv rows before that
  // step are kept, later ones dropped (the resumed path writes them again).
  RunWriter(const std::filesystem::path& dir, const assembly::Model& model, int from);
  // Writes states/step-NNNNN.csv and rewrites path.csv with the new row.
  void add(const continuation::Step& step);
  // Writes summary.txt (the full summary).
  void finish(const continuation::Summary& summary);
  // Writes checkpoint.bin, from which `run --resume` goes on.
  void checkpoint(const continuation::Checkpoint& c);
  const std::filesystem::path& dir() const { return dir_; }

 private:
  std::filesystem::path dir_;
  const assembly::Model& model_;
  std::string path_csv_, broken_csv_;
};

// A state as written in states/: current x, y and rotation per grain.
struct State {
  std::vector<double> x, y, rotation;
};
// Reads DIR/checkpoint.bin; throws std::runtime_error naming the file if it is missing or not one.
continuation::Checkpoint read_checkpoint(const std::filesystem::path& file);

// Per grain: half of each intact pair's energy parts (broken: 1 = the pair has failed; may be empty).
struct GrainEnergies {
  std::vector<double> stretch, bend, slide;
};
GrainEnergies grain_energies(const assembly::Model& model, const std::vector<double>& u,
                             const std::vector<std::uint8_t>& broken);

// DIR/vtk/grains-NNNNN.vtp (a vertex per grain at its current centre; point data radius, rotation,
// ux, uy, energy and its parts) and DIR/vtk/bonds-NNNNN.vtp (a line per pair of model/pairs.csv;
// cell data the strains stretch, bend, slide, the energy, broken and contact 0/1) of one state.
void write_vtk_step(const std::filesystem::path& dir, const assembly::Model& model, int step, double lambda,
                    const std::vector<double>& u, const std::vector<std::uint8_t>& broken);
// DIR/vtk/grains.pvd and bonds.pvd: one data set per step (timestep = step).
void write_vtk_collections(const std::filesystem::path& dir, const std::vector<int>& steps);

// Reads states/step-NNNNN.csv back (for rendering and checks); throws naming the file.
State read_state(const std::filesystem::path& file);

}  // namespace lagrain::output
