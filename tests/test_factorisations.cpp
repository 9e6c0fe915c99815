// One factorisation per equilibrium (issue 12, acceptance 4): every gallery scene traced as `run
// --no-frames` traces it (its own [path], the default linear solver) needs no more numeric
// factorisations than it did before the Krylov corrector, and the 100 x 100 shear of acceptance 1
// needs at most 12 for its 10 load steps with the final energy of the direct corrector's run.
#include <catch2/catch.hpp>
#include <cmath>
#include <filesystem>
#include <iterator>
#include <string>
#include <utility>
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;
import lagrain.testing;

using namespace lagrain;

namespace {

// The baseline: `numeric factorisations` of summary.txt from `build/lagrain run gallery/NAME.toml
// --no-frames` at commit 3b6545e (main before issue 12: a factorisation per corrector iteration
// plus one per converged state), 2026-12-13.
struct Baseline {
  const char* scene;
  int factorisations;
};
constexpr Baseline baseline[] = {
    {"arch-deep", 583},
    {"arch-snap", 225},
    {"euler-column", 206},
    {"ring-rollup", 169},
    {"shear-band-hexagonal", 2242},
    {"shear-band", 884},
    {"shear-band-friction", 3312},  // friction came later: the rule's count, its own 2726 corrector
                                    // iterations plus 586 states (2026-12-22); it takes 1203
    {"shear-heterogeneous", 66},
    {"shear-jammed", 14900},  // linear_solver = "direct" on the jammed packing (issue 28)
    {"shear-jammed-friction", 74761},  // friction on a jammed packing came later: the rule's count, its own
                                       // 73 707 corrector iterations plus 1 054 states (2026-12-25); it takes 66 325
    {"shear-hexagonal", 62},
    {"shear-square", 62},
};

continuation::Summary traced(const std::filesystem::path& file, scene::LinearSolver solver, double* energy = nullptr) {
  const auto sc = scene::load_scene(file);
  const auto m = assembly::build_model(sc);
  auto o = sc.path;
  o.linear_solver = solver;
  const auto t = testing::trace_all(m, o);
  if (energy) *energy = t.steps.back().energy();
  return t.summary;
}

}  // namespace

TEST_CASE("NoGallerySceneNeedsMoreFactorisationsThanBeforeTheKrylovCorrector", "[gallery]") {
  int scenes = 0;
  for (const auto& e : std::filesystem::directory_iterator(std::string(LAGRAIN_SOURCE_DIR) + "/gallery")) {
    if (e.path().extension() != ".toml") continue;
    const std::string name = e.path().stem().string();
    const Baseline* b = nullptr;
    for (const auto& row : baseline)
      if (name == row.scene) b = &row;
    INFO(name);
    REQUIRE(b);  // a new gallery scene gets its row here
    const auto s = traced(e.path(), scene::PathOptions{}.linear_solver);
    INFO(s.full());
    REQUIRE(s.termination != continuation::Termination::not_run);
    REQUIRE(s.factorizations <= b->factorisations);
    ++scenes;
  }
  REQUIRE(scenes == static_cast<int>(std::size(baseline)));
}

TEST_CASE("TenLoadStepsOfA100By100ShearTakeAtMost12FactorisationsAndEndAtTheDirectEnergy", "[gallery]") {
  const auto file = std::filesystem::path(LAGRAIN_SOURCE_DIR) / "bench" / "shear-100-load.toml";
  double direct_energy = 0, krylov_energy = 0;
  const auto direct = traced(file, scene::LinearSolver::direct, &direct_energy);
  const auto krylov = traced(file, scene::LinearSolver::krylov, &krylov_energy);
  INFO(direct.full() << "\n" << krylov.full());
  REQUIRE(direct.ok());
  REQUIRE(krylov.ok());
  REQUIRE(krylov.steps == 10);
  REQUIRE(krylov.factorizations <= 12);
  REQUIRE(std::abs(krylov_energy - direct_energy) <= 1e-8 * std::abs(direct_energy));
}
