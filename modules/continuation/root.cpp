// The one root finder of the path follower: regula falsi with the Illinois modification, on the
// step length from a converged state, used to locate folds, bifurcations and failure thresholds.
module;
#include <memory>
#include <functional>
module lagrain.continuation;
import :tracer;

namespace lagrain::continuation {

Bracket illinois(Bracket br, const RootSearch& search) {
  Side last = Side::stop;
  for (int it = 0; it < search.max_trials; ++it) {
    if (search.done(br)) break;
    const double mid = 0.5 * (br.a + br.b);
    double c = mid;
    if (!search.secant_ok || search.secant_ok(br)) {
      const double secant = br.b - br.fb * (br.b - br.a) / (br.fb - br.fa);
      if (secant > br.a && secant < br.b) c = secant;
    }
    double fc = 0;
    Side side = search.trial(c, fc);
    if (side == Side::failed && c != mid) side = search.trial(c = mid, fc);  // the secant point failed: bisect
    if (side == Side::failed || side == Side::stop) break;
    if (side == Side::upper) {
      br.b = c, br.fb = fc;
      if (last == Side::upper) br.fa *= 0.5;  // the same end twice: halve the other's weight (Illinois)
    } else {
      br.a = c, br.fa = fc;
      if (last == Side::lower) br.fb *= 0.5;
    }
    last = side;
  }
  return br;
}

}  // namespace lagrain::continuation
