// lagrain.output — the run folder of the contract: model/, path.csv, states/, summary.txt, and the
// checkpoint a killed run resumes from. Every file goes through lagrain.io's atomic writer, so a
// killed run never leaves a torn file; every double is written with 17 significant digits so it
// reads back exactly.
module;
#include <cstdint>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>
export module lagrain.output;
import lagrain.io;
import lagrain.assembly;
import lagrain.continuation;

export namespace lagrain::output {

// The one atomic writer and whole-file reader are lagrain.io's; named here too, for the commands
// that write through output.
using io::read_all;
using io::write_atomic;

// 17 significant digits: reads back to the same double.
std::string number(double v);

// "step-00012" and friends.
std::string step_name(int step);

// The files are formatted and written in order on a thread of their own while the path goes on
// (io::Background; in the caller when the run uses one thread): a write that fails throws from a
// later call, naming the file, and close() returns once every file is written.
class RunWriter {
 public:
  // Creates dir (and its model/, states/), removes states, frames and the checkpoint of an earlier
  // run there, and writes model/*.csv. Throws std::runtime_error naming the path on failure.
  RunWriter(const std::filesystem::path& dir, const assembly::Model& model, const std::string& scene_text);
  // Takes up an earlier run in dir at step `from`: its path.csv and broken.csv rows before that
  // step are kept, later ones dropped (the resumed path writes them again).
  RunWriter(const std::filesystem::path& dir, const assembly::Model& model, int from);
  // Writes states/step-NNNNN.csv (and, with contact, states/contacts-NNNNN.csv) and rewrites
  // path.csv with the new row.
  void add(const continuation::Step& step);
  // Writes summary.txt (the full summary).
  void finish(const continuation::Summary& summary);
  // Waits until every file above is written; throws the first failure.
  void close();
  // Writes checkpoint.bin (framed: see read_checkpoint), from which `run --resume` goes on.
  void checkpoint(const continuation::Checkpoint& c);
  const std::filesystem::path& dir() const { return dir_; }
  // Per pair: 1 once it has failed, as model/broken.csv says up to the last state added.
  const std::vector<std::uint8_t>& broken() const { return broken_; }

 private:
  std::filesystem::path dir_;
  void write_model(const std::string& scene_text) const;  // model/*.csv and scene.toml
  const assembly::Model& model_;
  std::string path_csv_, broken_csv_, descents_csv_;
  std::vector<std::uint8_t> broken_;  // per pair: 1 once failed, as of the last state added
  io::Background background_;  // last: its jobs (which use the members above) end first
};

// One row of path.csv, as RunWriter writes it.
struct PathRow {
  int step = 0;
  double lambda = 0, energy = 0, stretch = 0, bend = 0, slide = 0, reaction = 0;
  int iterations = 0;
  double residual = 0;
  int negative_eigenvalues = 0;
  continuation::Event event = continuation::Event::none;
  double load_displacement = 0;
  int contacts = 0;       // active contacts (issue 11; 0 in a path.csv without the column)
  double contact = 0;     // contact energy
  double dissipated = 0;  // frictional work from the path's start (0 in a path.csv without the column)
};
// Reads a run's path.csv; throws std::runtime_error naming the file (and line) if it is not one.
std::vector<PathRow> read_path(const std::filesystem::path& path_csv);

// A state as written in states/: current x, y and rotation per grain.
struct State {
  std::vector<double> x, y, rotation;
};
// Per grain: half of each intact pair's energy parts (broken: 1 = the pair has failed; may be empty).
struct GrainEnergies {
  std::vector<double> stretch, bend, slide;
};
GrainEnergies grain_energies(const assembly::Model& model, const std::vector<double>& u,
                             const std::vector<std::uint8_t>& broken);

// DIR/vtk/grains-NNNNN.vtp (a vertex per grain at its current centre; point data radius, rotation,
// ux, uy, energy and its parts) and DIR/vtk/bonds-NNNNN.vtp (a line per pair of model/pairs.csv,
// then one per active contact, as path.csv counts them, with the pairs not `broken`; cell data the
// strains stretch, bend, slide, the energy, broken, contact 0/1 and overlap) of one state.
// With friction (its state at u), the contact cells' energy holds the tangential spring's and three more
// arrays say each contact's normal force, tangential force (along t = (-n_y, n_x)) and slipping 0/1.
void write_vtk_step(const std::filesystem::path& dir, const assembly::Model& model, int step, double lambda,
                    const std::vector<double>& u, const std::vector<std::uint8_t>& broken,
                    const assembly::FrictionState* friction = nullptr);
// DIR/vtk/grains.pvd and bonds.pvd: one data set per step (timestep = step).
void write_vtk_collections(const std::filesystem::path& dir, const std::vector<int>& steps);

// Reads states/step-NNNNN.csv back (for rendering and checks); throws naming the file.
State read_state(const std::filesystem::path& file);

// checkpoint.bin: a header (magic, format version, the model's sizes and fingerprint — grains,
// pairs, constants, constraints, loads, failure thresholds —, the payload's size and FNV-1a
// checksum, the header's own checksum), then the payload. A checkpoint that is damaged or belongs
// to another model is refused: CheckpointError, one line naming the file and what differs.
class CheckpointError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
continuation::Checkpoint read_checkpoint(const std::filesystem::path& file, const assembly::Model& model);
// The same from bytes in memory (`name` is used in messages): what read_checkpoint and the fuzzer call.
continuation::Checkpoint parse_checkpoint(std::string_view bytes, const assembly::Model& model, std::string_view name);
// The framed bytes of a checkpoint of `model` (what RunWriter::checkpoint writes), and the same
// around payload bytes as they are (the fuzzer's way past the checksums to deserialize).
std::string frame_checkpoint(const continuation::Checkpoint& c, const assembly::Model& model);
std::string frame_payload(std::string_view payload, const assembly::Model& model);

// The payload alone, unframed: every field of the Checkpoint; deserialize checks every size against
// the bytes left before using it and throws std::runtime_error on a short or malformed payload.
std::string serialize(const continuation::Checkpoint& c);
continuation::Checkpoint deserialize(std::string_view bytes);

}  // namespace lagrain::output
