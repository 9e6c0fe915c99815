// `lagrain bench --jammed`: the jammed generator at several sizes (time, packing fraction, contacts
// per grain, rattlers), then one Riks step of the cemented packing it made, sheared (docs/performance.md, Jammed packings).
module;
#include <chrono>
#include <cstdio>
#include <vector>
module lagrain.app;
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;

namespace lagrain::app {

using Clock = std::chrono::steady_clock;

scene::Scene jammed_shear(int count) {
  scene::Scene sc;
  sc.file = "bench-jammed.toml";
  sc.grains.lattice = scene::Lattice::jammed;
  sc.grains.count = count;
  sc.grains.contact_tolerance = 1e-3;
  sc.render.frames = false;
  scene::Constraint bottom, top;
  bottom.select.kind = scene::SelectKind::bottom;
  top.select.kind = scene::SelectKind::top;
  bottom.ux = bottom.uy = bottom.rotation = 0.0;
  top.ux = 1.0, top.uy = 0.0, top.rotation = 0.0;
  sc.constraints = {bottom, top};
  return sc;
}

int bench_jammed(const std::vector<int>& counts) {
  std::printf("Jammed bidisperse packings (size ratio 1.4, walls, seed 1), then one Riks step of the cemented\n"
              "packing sheared (bottom clamped, top moved; contact_tolerance 1e-3, step 0.01)\n");
  std::printf("%9s %10s %9s %9s %9s %7s %11s %10s %10s\n", "grains", "model s", "fraction", "contacts", "rattlers",
              "minim.", "iterations", "step s", "total s");
  for (int count : counts.empty() ? std::vector<int>{1000, 10000, 100000} : counts) {
    const auto sc = jammed_shear(count);
    const auto t1 = Clock::now();
    const auto model = assembly::build_model(sc);  // the packing, its pairs and constraints
    const double build = since(t1);
    const auto& rep = model.jammed;
    std::printf("%9d %10.2f %9.4f %9.3f %8.1f%% %7d %11d", count, build, rep.packing_fraction, rep.contacts_per_grain,
                100.0 * rep.rattlers / count, rep.minimisations, rep.iterations);
    std::fflush(stdout);
    scene::PathOptions p;
    p.step = 0.01;
    p.max_steps = 1;
    const auto t2 = Clock::now();
    const auto summary = continuation::trace(model, p, nullptr);
    const double step = since(t2);
    std::printf(" %10.2f %10.2f\n", step, build + step);
    std::printf("  %s\n", summary.brief().c_str());
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace lagrain::app
