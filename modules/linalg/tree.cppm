// lagrain.linalg:tree — a supernodal factor's elimination tree cut into disjoint subtrees ("pieces")
// that threads work on at once, and what runs on them (tree.cpp): the LL^T itself (left-looking, as
// CHOLMOD's) and the solves in double and single precision. The pieces depend on
// the factor's structure alone, never on the thread count, so every thread count gives the same bits.
// Not exported: sparse.cpp uses it on CHOLMOD's symbolic analysis.
module;
#include <cstddef>
#include <vector>
module lagrain.linalg:tree;
import lagrain.linalg;

namespace lagrain::linalg {

// A supernodal factor's structure in CHOLMOD's arrays: supernode k holds columns super[k] ..
// super[k+1] - 1 and rows rows[pi[k] .. pi[k+1]) (ascending, its own columns first); its values start
// at px[k], column-major with leading dimension pi[k+1] - pi[k]. Row i of L is row perm[i] of A.
struct Supernodal {
  int n = 0, nsuper = 0;
  const int *super = nullptr, *pi = nullptr, *px = nullptr, *rows = nullptr, *perm = nullptr;
};

class Tree {
 public:
  // split = false: one piece, the whole forest in CHOLMOD's order (a plain serial sweep). Else the
  // heaviest subtrees are cut at their roots until there are at least kPieces of them; the roots cut off are
  // the "top", done after the pieces. A's entries are mapped into L for factorize().
  static constexpr int kPieces = 4;
  Tree(const Supernodal& L, const SymmetricMatrix& A, bool split);

  // Lx (px[nsuper] entries) = the Cholesky factor of P A P^T; false when a pivot is not positive
  // (A is not positive definite; Lx is then partly computed).
  bool factorize(const SymmetricMatrix& A, double* Lx, int threads) const;
  // x = (L L^T)^-1 b in A's numbering, with L's values Lx in double or single precision.
  void solve(const double* Lx, const std::vector<double>& b, std::vector<double>& x, int threads) const;
  void solve(const float* Lx, const std::vector<double>& b, std::vector<double>& x, int threads) const;
  // z = L L^T v in L's (permuted) numbering, on one thread (precondition()'s check of a factor in one piece).
  void product(const double* Lx, const std::vector<double>& v, std::vector<double>& z) const;
  // out = Lx in single precision (out holds px[nsuper] entries).
  void to_single(const double* Lx, float* out, int threads) const;
  int pieces() const { return static_cast<int>(pieces_.size()); }

 private:
  struct Piece {
    int first = 0, last = 0;  // supernodes first .. last (a subtree, or the whole forest)
    int bound = 0;            // its last column: its rows beyond it are the top's
  };
  template <class T>
  void solve_in_place(const T* Lx, T* y, int threads) const;
  struct Work {
    std::vector<int> map;   // row -> its place among the rows of the supernode being factorised
    std::vector<double> C;  // one descendant's update
  };
  // L_s -= L_d(rows qa .. end) L_d(rows qa .. qb)^T, the rows qa .. qb of d being columns of s.
  void update(int d, int qa, int qb, const double* Lx, double* Ls, int k1, int nsrow, Work& w) const;
  // Supernode s, its updates from the lists; piece -1 for the top (its parts on `threads`).
  bool factor_supernode(int s, const double* Ax, double* Lx, Work& w, int piece, int threads) const;
  static constexpr int kTopParts = 8;

  Supernodal L_;
  std::vector<int> colsuper_;    // supernode of each column
  std::vector<Piece> pieces_;
  std::vector<int> top_;         // the top's supernodes, ascending
  std::vector<int> top_index_;   // of each supernode in top_, -1 if in a piece
  std::vector<int> top_slot_;    // of each column of the top, its slot in a piece's sums, else -1
  std::vector<int> top_cols_;    // the top's columns, by slot
  int top_columns_ = 0;
  std::vector<int> order_;       // the pieces, heaviest first (the order threads take them in)
  std::vector<std::size_t> a_start_;  // A's entries of supernode s: a_src_/a_dst_[a_start_[s] .. a_start_[s+1])
  std::vector<int> a_src_;
  std::vector<long> a_dst_;
  int max_rows_ = 0;
  std::size_t max_update_ = 0;  // largest update block (rows x columns) one supernode makes for another
  // The lists of the left-looking sweep (factorize): made per call, mutable scratch.
  mutable std::vector<int> head_, next_, lpos_, head_top_;
  mutable std::vector<Work> work_;  // one per thread
};

}  // namespace lagrain::linalg
