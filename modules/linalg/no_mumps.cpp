// lagrain.linalg without MUMPS (configured with LAGRAIN_MUMPS=OFF, or MPI/MUMPS not installed): one
// process, no MPI; "mumps" is refused by SolverOptions::validate() and by the commands, exit 2.
module;
#include <memory>
#include <stdexcept>
#include <vector>
module lagrain.linalg;
import :mumps;

namespace lagrain::linalg {

struct Mumps::State {};

bool mumps_built() { return false; }
Ranks start_mpi() { return {}; }
Ranks ranks() { return {}; }
bool same_everywhere(unsigned long long, int* first_other) {
  if (first_other) *first_other = 0;
  return true;
}
int serve() { return 0; }
void release(int) {}
void send(const Command&) {}
void serve_mumps(const Command&) {}
int world_handle() { return 0; }
int self_handle() { return 0; }
std::vector<double> peak_mib(bool reset) { return {own_peak_mib(reset)}; }

Mumps::Mumps(const SolverOptions&) { throw std::runtime_error("this lagrain was built without MUMPS"); }
Mumps::~Mumps() = default;
FactorStatus Mumps::factorize(const SymmetricMatrix&, SolverStats&, int&) { return FactorStatus::singular; }
void Mumps::new_pattern() {}
bool Mumps::solve(const std::vector<double>&, std::vector<double>&) { return false; }
bool Mumps::factorised() const { return false; }

}  // namespace lagrain::linalg
