// `lagrain bench --friction`: what friction costs where it has nothing to do. Five Riks steps of a
// sheared square membrane without failure (every grain bonded: no contact) with [contact] friction 0
// and 0.5, interleaved rounds, medians and their ratio (docs/performance.md, Friction).
module;
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <vector>
module lagrain.app;
import lagrain.scene;
import lagrain.assembly;
import lagrain.continuation;

namespace lagrain::app {

int bench_friction(const std::vector<int>& sides, int repeats) {
  using Clock = std::chrono::steady_clock;
  std::printf("Five Riks steps (step 0.01) of a sheared square membrane without failure, [contact] friction 0\n"
              "and 0.5, %d interleaved rounds, medians\n", repeats);
  std::printf("%9s %14s %14s %8s %11s\n", "grains", "friction 0 s", "friction 0.5 s", "ratio", "iterations");
  for (int side : sides.empty() ? std::vector<int>{100} : sides) {
    std::vector<double> t[2];
    int iterations[2] = {0, 0};
    for (int r = 0; r < std::max(repeats, 1); ++r)
      for (int k = 0; k < 2; ++k) {
        auto sc = sheared(side);
        sc.contact.friction = k == 0 ? 0.0 : 0.5;
        const auto model = assembly::build_model(sc);
        scene::PathOptions p;
        p.step = 0.01;
        p.max_steps = 5;
        const auto t0 = Clock::now();
        const auto summary = continuation::trace(model, p, nullptr);
        t[k].push_back(since(t0));
        iterations[k] = summary.iterations;
      }
    for (auto& v : t) std::sort(v.begin(), v.end());
    const double a = t[0][t[0].size() / 2], b = t[1][t[1].size() / 2];
    std::printf("%9d %14.3f %14.3f %8.3f %5d / %-5d\n", side * side, a, b, b / a, iterations[0], iterations[1]);
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace lagrain::app
