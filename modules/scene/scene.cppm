// lagrain.scene — a TOML scene file turned into validated plain data.
// First step of the data flow: nothing here knows about grains, energies or solvers; it only
// knows which keys exist, their types, their defaults and their ranges.
module;
#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>
export module lagrain.scene;
export import lagrain.continuation.options;
export import lagrain.render.options;

export namespace lagrain::scene {

// Every problem with a scene is reported as one line: "FILE:LINE: key 'K': what is wrong".
class SceneError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class Lattice { square, hexagonal, file, jammed };

// Grains that no interaction joins to the rest and nothing prescribes (rattlers, floating pieces).
enum class Loose {
  pin,     // kept; what no bond or contact holds is pinned until something does (docs/model.md, Zero modes)
  drop,    // removed from the model (listed in the summary)
  refuse,  // the scene is an error
};

struct GrainsOptions {
  Lattice lattice = Lattice::square;
  int nx = 10;                      // grains per row
  int ny = 1;                       // rows
  double radius = 0.5;              // touching grains: spacing 2*radius; jammed: the small grains' radius
  std::filesystem::path file;       // lattice = "file": absolute (resolved against the scene's folder)
  double contact_tolerance = 1e-6;  // relative gap still counted as an interaction
  // lattice = "jammed": a bidisperse packing made at its jamming point between four walls.
  int count = 0;                    // grains (required)
  double size_ratio = 1.4;          // large / small radius, half the grains large (the standard 2D glass former)
  double aspect = 1.0;              // width / height of the box
  std::uint64_t seed = 1;           // of the random initial positions
  Loose loose = Loose::pin;
};

struct Scatter {
  bool a = false, b = false, c = false;  // which constants are scattered
  double amplitude = 0.0;                // factor uniform in [1-amplitude, 1+amplitude]
  std::uint64_t seed = 1;
};

struct InteractionOptions {
  double a = 1.0;  // stretching stiffness
  double b = 0.1;  // bending stiffness
  double c = 0.5;  // sliding stiffness
  Scatter scatter;
};

// Failure of interactions: a pair breaks for good when one of its measures reaches its threshold.
struct FailureScatter {
  bool stretch = false, slide = false, bend = false, energy = false;  // which thresholds are scattered
  double amplitude = 0.0;                // factor uniform in [1-amplitude, 1+amplitude]
  std::uint64_t seed = 1;
};

struct FailureOptions {
  std::optional<double> stretch;  // dl >= stretch (tension), or |dl| >= stretch with both_signs
  std::optional<double> slide;    // |dg| >= slide
  std::optional<double> bend;     // |db| >= bend
  std::optional<double> energy;   // pair energy >= energy
  bool both_signs = false;        // stretch_sign = "both": compression breaks too
  FailureScatter scatter;
  bool any() const { return stretch || slide || bend || energy; }
};

// [contact]: frictionless unilateral contact between grains no intact interaction joins.
struct ContactOptions {
  bool enabled = true;              // on by default: no scene gets interpenetrating grains
  std::optional<double> stiffness;  // k of (k/2) overlap^2; unset: [interactions] a
  double friction = 0;              // Coulomb coefficient mu; 0: frictionless
  std::optional<double> tangential_stiffness;  // k_t of the tangential spring; unset: stiffness
};

enum class SelectKind { bottom, top, left, right, all, ids, box };

struct Selection {
  SelectKind kind = SelectKind::all;
  std::vector<long> ids;                 // kind = ids
  std::array<double, 4> box{};           // kind = box: xmin, ymin, xmax, ymax
  int line = 0;                          // source line of the table, for error messages
};

// A [[constraint]]: each named component is prescribed as value * lambda; unnamed stay free.
struct Constraint {
  Selection select;
  std::optional<double> ux, uy, rotation;
};

// A [[load]]: forces and moment per unit lambda on every selected grain.
struct Load {
  Selection select;
  double fx = 0.0, fy = 0.0, moment = 0.0;
};

// [path] and [render] are options of the algorithms that use them, defined beside those (with
// their validate()); the scene names them as it always has.
using continuation::Method;
using continuation::Branch;
using continuation::Unstable;
using continuation::LinearSolver;
using continuation::Factorization;
using continuation::PathOptions;
using render::ColorField;
using render::RenderOptions;

// [output]: extra files of the run folder.
struct OutputOptions {
  bool vtk = false;             // DIR/vtk/*.vtp and *.pvd for ParaView (also `run --vtk`)
};

struct Scene {
  std::filesystem::path file;   // the scene file itself
  std::string title;
  GrainsOptions grains;
  InteractionOptions interactions;
  FailureOptions failure;
  ContactOptions contact;
  std::vector<Constraint> constraints;
  std::vector<Load> loads;
  PathOptions path;
  RenderOptions render;
  OutputOptions output;
};

// Reads and validates a scene; throws SceneError naming file, line and key.
Scene load_scene(const std::filesystem::path& file);
// The same from text already in memory (`file` is used for messages and relative paths).
Scene parse_scene(const std::string& text, const std::filesystem::path& file);

// One key a scene may have. The reader allows exactly the keys of this table in each of its tables
// (and lists them when it meets another); `lagrain keys [--markdown]` prints it and docs/keys.md
// holds its Markdown. A key is one line of the table in scene.cpp, beside the code that reads it.
struct Key {
  std::string section;        // the table as a scene writes it: "" (top level), "[grains]", "[[constraint]]"
  std::string name;
  std::string type;           // "string", "integer", "float", "boolean", "table", "array of strings", ...
  std::string default_value;  // as a scene writes it, from the code's defaults; or what holds without the key
  std::string meaning;
  std::string allowed;        // the values the reader accepts
};
const std::vector<Key>& scene_keys();
// The table as text for a terminal (a block per section), or as one Markdown table (docs/keys.md).
std::string keys_text(bool markdown);

// The scene file's spelling of a selection kind ("bottom", "ids", ...), for later messages.
std::string_view to_string(SelectKind kind);

}  // namespace lagrain::scene
