// lagrain.linalg's pieces of a supernodal elimination tree (tree.cppm): the left-looking LL^T of
// CHOLMOD's t_cholmod_super_numeric on its symbolic analysis, with the disjoint subtrees at once, one
// BLAS thread each, then the top on every thread; and the solves on the same pieces (the product
// L L^T v, for a factor in one piece, on one thread). A piece's updates to the top go into lists
// (factorisation) or sums (solves) of its own, taken in piece order afterwards, so the bits do not
// depend on which thread did what.
module;
#include <dlfcn.h>
#include <omp.h>
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <numeric>
#include <stdexcept>
#include <vector>
module lagrain.linalg;
import :tree;

namespace lagrain::linalg {
namespace {

// The BLAS and LAPACK CHOLMOD was linked with, found in the process (no link of our own).
using Syrk = void (*)(const char*, const char*, const int*, const int*, const double*, const double*, const int*,
                      const double*, double*, const int*);
using Gemm = void (*)(const char*, const char*, const int*, const int*, const int*, const double*, const double*,
                      const int*, const double*, const int*, const double*, double*, const int*);
using Potrf = void (*)(const char*, const int*, double*, const int*, int*);
using Trsm = void (*)(const char*, const char*, const char*, const char*, const int*, const int*, const double*,
                      const double*, const int*, double*, const int*);
struct Blas {
  Syrk syrk = reinterpret_cast<Syrk>(dlsym(RTLD_DEFAULT, "dsyrk_"));
  Gemm gemm = reinterpret_cast<Gemm>(dlsym(RTLD_DEFAULT, "dgemm_"));
  Potrf potrf = reinterpret_cast<Potrf>(dlsym(RTLD_DEFAULT, "dpotrf_"));
  Trsm trsm = reinterpret_cast<Trsm>(dlsym(RTLD_DEFAULT, "dtrsm_"));
};
const Blas& blas() {
  static const Blas b = [] {
    Blas x;
    if (!x.syrk || !x.gemm || !x.potrf || !x.trsm) throw std::runtime_error("BLAS/LAPACK (dsyrk, dgemm, dpotrf, dtrsm) not found");
    return x;
  }();
  return b;
}

bool wide_cpu() {
  static const bool wide = [] {
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  }();
  return wide;
}

// An update of at most this many multiply-adds is ours, not the BLAS's: the call's overhead and its
// lock cost more (numeric factorisation at 2.5e5 grains 10% faster; flat from 4e3 to 6e4).
constexpr long kSmallUpdate = 16384;

// C's lower part (m2 x m1, leading dimension m2) = D D^T's columns 0..m1, D the m2 x ndcol block at Ld.
[[gnu::always_inline]] inline void small_update(const double* Ld, int ndrow, int ndcol, int m1, int m2, double* C) {
  for (int j = 0; j < m1; ++j) {
    double* Cj = C + long(j) * m2;
    for (int i = j; i < m2; ++i) Cj[i] = 0;
    for (int k = 0; k < ndcol; ++k) {
      const double* Dk = Ld + long(k) * ndrow;
      const double a = Dk[j];
      for (int i = j; i < m2; ++i) Cj[i] += Dk[i] * a;
    }
  }
}
void small_update_plain(const double* Ld, int ndrow, int ndcol, int m1, int m2, double* C) {
  small_update(Ld, ndrow, ndcol, m1, m2, C);
}
__attribute__((target("avx2,fma"))) void small_update_wide(const double* Ld, int ndrow, int ndcol, int m1, int m2,
                                                           double* C) {
  small_update(Ld, ndrow, ndcol, m1, m2, C);
}

}  // namespace

Tree::Tree(const Supernodal& L, const SymmetricMatrix& A, bool split) : L_(L) {
  const int ns = L.nsuper, n = L.n;
  colsuper_.assign(n, 0);
  std::vector<int> parent(ns, -1), first(ns);
  std::vector<double> weight(ns);
  for (int s = 0; s < ns; ++s) {
    const int nc = L.super[s + 1] - L.super[s], nr = L.pi[s + 1] - L.pi[s];
    for (int c = L.super[s]; c < L.super[s + 1]; ++c) colsuper_[c] = s;
    max_rows_ = std::max(max_rows_, nr);
    first[s] = s;
    weight[s] = double(nc) * nr * nr;  // about the flops it costs and makes its ancestors spend
  }
  bool postordered = true;  // a subtree is then supernodes first[s] .. s
  std::vector<int> size(ns, 1);
  for (int s = 0; s < ns; ++s) {
    const int nc = L.super[s + 1] - L.super[s], nr = L.pi[s + 1] - L.pi[s];
    if (nr > nc) parent[s] = colsuper_[L.rows[L.pi[s] + nc]];
    // Rows and their groups: the largest update one supernode makes for an ancestor.
    for (int q = nc; q < nr;) {
      int g = q;
      while (g < nr && colsuper_[L.rows[L.pi[s] + g]] == colsuper_[L.rows[L.pi[s] + q]]) ++g;
      max_update_ = std::max(max_update_, std::size_t(nr - q) * std::size_t(g - q));
      q = g;
    }
    if (parent[s] >= 0) {
      const int p = parent[s];
      postordered = postordered && p > s;
      first[p] = std::min(first[p], first[s]);
      weight[p] += weight[s];
      size[p] += size[s];
    }
  }
  for (int s = 0; s < ns && postordered; ++s) postordered = size[s] == s - first[s] + 1;
  std::vector<std::vector<int>> children(ns);
  std::vector<int> candidates;
  for (int s = 0; s < ns; ++s) (parent[s] < 0 ? candidates : children[parent[s]]).push_back(s);
  std::vector<char> top(ns, 0);
  // Cut the heaviest subtree at its root until there are enough pieces (a leaf cannot be cut).
  while (split && postordered && static_cast<int>(candidates.size()) < kPieces) {
    const auto h = std::ranges::max_element(candidates, {}, [&](int s) { return weight[s]; });
    const int r = *h;
    if (children[r].empty()) break;
    top[r] = 1;
    candidates.erase(h);
    candidates.insert(candidates.end(), children[r].begin(), children[r].end());
  }
  top_index_.assign(ns, -1);
  top_slot_.assign(n, -1);
  if (std::ranges::count(top, 1) == 0) {
    pieces_.push_back({0, ns - 1, n - 1});
  } else {
    std::ranges::sort(candidates);
    for (int r : candidates) pieces_.push_back({first[r], r, L.super[r + 1] - 1});
    for (int s = 0; s < ns; ++s)
      if (top[s]) {
        top_index_[s] = static_cast<int>(top_.size());
        top_.push_back(s);
        for (int c = L.super[s]; c < L.super[s + 1]; ++c) top_slot_[c] = top_columns_++, top_cols_.push_back(c);
      }
  }
  // Heaviest pieces first, for the threads that take them in turn.
  order_.resize(pieces_.size());
  std::iota(order_.begin(), order_.end(), 0);
  std::ranges::sort(order_, [&](int a, int b) {
    const double wa = weight[pieces_[a].last], wb = weight[pieces_[b].last];
    return wa != wb ? wa > wb : a < b;
  });
  if (!split) return;
  // A's upper triangle (A's numbering) into L's lower one (L's): its entries, grouped by supernode.
  std::vector<int> pinv(n);
  for (int k = 0; k < n; ++k) pinv[L.perm[k]] = k;
  const auto place = [&](int r, int c, int& s) {
    int i = pinv[r], j = pinv[c];
    if (i < j) std::swap(i, j);
    s = colsuper_[j];
    const int* begin = L.rows + L.pi[s];
    const int* at = std::lower_bound(begin, L.rows + L.pi[s + 1], i);
    if (at == L.rows + L.pi[s + 1] || *at != i) throw std::logic_error("Tree: an entry of A outside L's structure");
    return long(L.px[s]) + long(j - L.super[s]) * (L.pi[s + 1] - L.pi[s]) + (at - begin);
  };
  const std::size_t nnz = A.values.size();
  a_start_.assign(ns + 1, 0);
  std::vector<long> dst(nnz);
  std::vector<int> owner(nnz);
  for (int c = 0; c < n; ++c)
    for (int e = A.colptr[c]; e < A.colptr[c + 1]; ++e) {
      dst[e] = place(A.rowind[e], c, owner[e]);
      ++a_start_[owner[e] + 1];
    }
  std::partial_sum(a_start_.begin(), a_start_.end(), a_start_.begin());
  a_src_.resize(nnz);
  a_dst_.resize(nnz);
  std::vector<std::size_t> at(a_start_.begin(), a_start_.end() - 1);
  for (std::size_t e = 0; e < nnz; ++e) {
    const std::size_t k = at[owner[e]]++;
    a_src_[k] = static_cast<int>(e);
    a_dst_[k] = dst[e];
  }
}

void Tree::update(int d, int qa, int qb, const double* Lx, double* Ls, int k1, int nsrow, Work& w) const {
  const Blas& B = blas();
  const int ndcol = L_.super[d + 1] - L_.super[d], pdi = L_.pi[d], pdend = L_.pi[d + 1], ndrow = pdend - pdi;
  const int m1 = qb - qa, m2 = pdend - qa, m3 = m2 - m1;
  const double one = 1, zero = 0;
  const double* Ld = Lx + L_.px[d] + (qa - pdi);
  double* C = w.C.data();
  if (long(ndcol) * m1 * m2 <= kSmallUpdate) {
    (wide_cpu() ? small_update_wide : small_update_plain)(Ld, ndrow, ndcol, m1, m2, C);
  } else {
    B.syrk("L", "N", &m1, &ndcol, &one, Ld, &ndrow, &zero, C, &m2);
    if (m3 > 0) B.gemm("N", "T", &m3, &m1, &ndcol, &one, Ld + m1, &ndrow, Ld, &ndrow, &zero, C + m1, &m2);
  }
  for (int j = 0; j < m1; ++j) {
    double* Lc = Ls + long(L_.rows[qa + j] - k1) * nsrow;
    const double* Cj = C + long(j) * m2;
    for (int i = j; i < m2; ++i) Lc[w.map[L_.rows[qa + i]]] -= Cj[i];
  }
}

bool Tree::factor_supernode(int s, const double* Ax, double* Lx, Work& w, int piece, int threads) const {
  const Blas& B = blas();
  const int k1 = L_.super[s], k2 = L_.super[s + 1], nscol = k2 - k1, psi = L_.pi[s], nsrow = L_.pi[s + 1] - psi;
  double* Ls = Lx + L_.px[s];
  for (int i = 0; i < nsrow; ++i) w.map[L_.rows[psi + i]] = i;
  std::fill(Ls, Ls + long(nsrow) * nscol, 0.0);
  for (std::size_t e = a_start_[s]; e < a_start_[s + 1]; ++e) Lx[a_dst_[e]] = Ax[a_src_[e]];
  const int ntop = static_cast<int>(top_.size());
  // d goes on to the supernode of its next row: a piece's update of the top waits in its own list.
  const auto link = [&](int d, int target) {
    int& head = piece >= 0 && top_index_[target] >= 0 ? head_top_[std::size_t(piece) * ntop + top_index_[target]]
                                                      : head_[target];
    next_[d] = head;
    head = d;
  };
  // The rows of d in s start at lpos_[d]; where they end, and d moves on to its next supernode.
  const auto rows_in_s = [&](int d) {
    int q = L_.pi[d] + lpos_[d];
    while (q < L_.pi[d + 1] && L_.rows[q] < k2) ++q;
    return q;
  };
  const auto move_on = [&](int d, int q) {
    lpos_[d] = q - L_.pi[d];
    if (q < L_.pi[d + 1]) link(d, colsuper_[L_.rows[q]]);
  };
  if (top_index_[s] < 0) {
    for (int d = head_[s], dnext; d != -1; d = dnext) {
      dnext = next_[d];
      const int q = rows_in_s(d), qa = L_.pi[d] + lpos_[d];
      move_on(d, q);
      update(d, qa, q, Lx, Ls, k1, nsrow, w);
    }
    head_[s] = -1;
  } else {
    // The top: the pieces' lists in piece order, then its own; s's columns in parts of about equal
    // work (column j takes nsrow - j rows of each update), the parts at once, one BLAS thread each.
    std::vector<int> ds;
    const auto take = [&](int& head) {
      for (int d = head; d != -1; d = next_[d]) ds.push_back(d);
      head = -1;
    };
    for (int p = 0; p < pieces(); ++p) take(head_top_[std::size_t(p) * ntop + top_index_[s]]);
    take(head_[s]);
    std::vector<int> from(ds.size()), to(ds.size());
    for (std::size_t k = 0; k < ds.size(); ++k) from[k] = L_.pi[ds[k]] + lpos_[ds[k]], to[k] = rows_in_s(ds[k]);
    std::vector<int> cut{0};
    const double total = double(nscol) * (2.0 * nsrow - nscol + 1) / 2;
    double done = 0;
    for (int j = 0; j < nscol; ++j) {
      done += nsrow - j;
      if (done >= total * double(cut.size()) / kTopParts && j + 1 < nscol) cut.push_back(j + 1);
    }
    cut.push_back(nscol);
    const int parts = static_cast<int>(cut.size()) - 1;
    blas_threads(1);
#pragma omp parallel for schedule(dynamic, 1) num_threads(std::max(1, std::min(threads, parts)))
    for (int c = 0; c < parts; ++c) {
      Work& wc = work_[omp_get_thread_num()];
      if (&wc != &w)
        for (int i = 0; i < nsrow; ++i) wc.map[L_.rows[psi + i]] = i;
      for (std::size_t k = 0; k < ds.size(); ++k) {
        const int* r0 = L_.rows + from[k];
        const int qa = static_cast<int>(std::lower_bound(r0, L_.rows + to[k], k1 + cut[c]) - L_.rows);
        const int qb = static_cast<int>(std::lower_bound(r0, L_.rows + to[k], k1 + cut[c + 1]) - L_.rows);
        if (qb > qa) update(ds[k], qa, qb, Lx, Ls, k1, nsrow, wc);
      }
    }
    blas_threads(threads);
    for (std::size_t k = 0; k < ds.size(); ++k) move_on(ds[k], to[k]);
  }
  int info = 0;
  B.potrf("L", &nscol, Ls, &nsrow, &info);
  if (info != 0) return false;
  if (nsrow > nscol) {
    const int below = nsrow - nscol;
    const double one = 1;
    B.trsm("R", "L", "T", "N", &below, &nscol, &one, Ls, &nsrow, Ls + nscol, &nsrow);
    lpos_[s] = nscol;
    link(s, colsuper_[L_.rows[psi + nscol]]);
  }
  return true;
}

bool Tree::factorize(const SymmetricMatrix& A, double* Lx, int threads) const {
  if (a_start_.empty()) throw std::logic_error("Tree::factorize on a tree made without A's map (split = false)");
  const int ns = L_.nsuper, P = pieces();
  head_.assign(ns, -1);
  next_.assign(ns, -1);
  lpos_.assign(ns, 0);
  head_top_.assign(std::size_t(P) * top_.size(), -1);
  const int all = std::max(threads, 1);
  threads = std::min(all, P);
  if (static_cast<int>(work_.size()) < all) work_.resize(all);
  for (auto& w : work_) w.map.resize(L_.n), w.C.resize(std::max<std::size_t>(max_update_, 1));
  std::atomic<bool> failed{false};
  blas_threads(1);  // a thread per piece
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
  for (int k = 0; k < P; ++k) {
    const Piece& p = pieces_[order_[k]];
    Work& w = work_[omp_get_thread_num()];
    for (int s = p.first; s <= p.last && !failed.load(std::memory_order_relaxed); ++s)
      if (!factor_supernode(s, A.values.data(), Lx, w, order_[k], 1)) failed = true;
  }
  if (failed) return false;
  blas_threads(all);  // the top: large fronts, all threads in each BLAS call
  for (int s : top_)
    if (!factor_supernode(s, A.values.data(), Lx, work_[0], -1, all)) return false;
  return true;
}

namespace {

// The solves' sweeps of one supernode (always inlined into the two builds of them below).
template <class T>
[[gnu::always_inline]] inline void forward_sweep(const Supernodal& L, const int* slot, int s, const T* Lx, T* y, T* t,
                                                 int bound, T* delta) {
  const int nc = L.super[s + 1] - L.super[s], nr = L.pi[s + 1] - L.pi[s], no = nr - nc;
  const int* R = L.rows + L.pi[s] + nc;
  T* x1 = y + L.super[s];
  for (int i = 0; i < no; ++i) t[i] = 0;
  // Each column is one contiguous pass (vectorised), its triangle and the rows below together: in
  // two passes, each column's start was a cache miss (1.5x CHOLMOD's speed at 6.5e7 entries, not 2x).
  for (int j = 0; j < nc; ++j) {
    const T *a = Lx + L.px[s] + long(j) * nr, *below = a + nc;
    const T xj = x1[j] / a[j];
    x1[j] = xj;
    for (int i = j + 1; i < nc; ++i) x1[i] -= a[i] * xj;
    for (int i = 0; i < no; ++i) t[i] += below[i] * xj;
  }
  int i = 0;
  for (; i < no && R[i] <= bound; ++i) y[R[i]] -= t[i];
  for (; i < no; ++i) delta[slot[R[i]]] += t[i];
}

template <class T>
[[gnu::always_inline]] inline void backward_sweep(const Supernodal& L, int s, const T* Lx, T* y, T* t) {
  const int nc = L.super[s + 1] - L.super[s], nr = L.pi[s + 1] - L.pi[s], no = nr - nc;
  const int* R = L.rows + L.pi[s] + nc;
  T* x1 = y + L.super[s];
  for (int i = 0; i < no; ++i) t[i] = y[R[i]];
  for (int j = nc - 1; j >= 0; --j) {
    const T *a = Lx + L.px[s] + long(j) * nr, *below = a + nc;
    T in = 0, out = 0;
#pragma omp simd reduction(+ : in)
    for (int i = j + 1; i < nc; ++i) in += a[i] * x1[i];
#pragma omp simd reduction(+ : out)
    for (int i = 0; i < no; ++i) out += below[i] * t[i];
    x1[j] = (x1[j] - in - out) / a[j];
  }
}

// The plain build (the one-piece sweep, its bits as before pieces existed) and the one for pieces
// on a CPU with AVX2 and FMA (the sweeps are bound by arithmetic, not memory: 4 or 8 lanes, not 2).
template <class T>
void forward_plain(const Supernodal& L, const int* slot, int s, const T* Lx, T* y, T* t, int bound, T* delta) {
  forward_sweep(L, slot, s, Lx, y, t, bound, delta);
}
template <class T>
__attribute__((target("avx2,fma"))) void forward_wide(const Supernodal& L, const int* slot, int s, const T* Lx, T* y,
                                                       T* t, int bound, T* delta) {
  forward_sweep(L, slot, s, Lx, y, t, bound, delta);
}
template <class T>
void backward_plain(const Supernodal& L, int s, const T* Lx, T* y, T* t) {
  backward_sweep(L, s, Lx, y, t);
}
template <class T>
__attribute__((target("avx2,fma"))) void backward_wide(const Supernodal& L, int s, const T* Lx, T* y, T* t) {
  backward_sweep(L, s, Lx, y, t);
}

}  // namespace

template <class T>
void Tree::solve_in_place(const T* Lx, T* y, int threads) const {
  const int P = pieces(), n = L_.n;
  const bool wide = P > 1 && wide_cpu();
  const auto forward = wide ? forward_wide<T> : forward_plain<T>;
  const auto backward = wide ? backward_wide<T> : backward_plain<T>;
  std::vector<T> deltas(std::size_t(P) * top_columns_, T(0));
  threads = std::max(1, std::min(threads, P));
#pragma omp parallel num_threads(threads)
  {
    std::vector<T> t(max_rows_);
#pragma omp for schedule(dynamic, 1)
    for (int k = 0; k < P; ++k) {
      const Piece& p = pieces_[order_[k]];
      for (int s = p.first; s <= p.last; ++s)
        forward(L_, top_slot_.data(), s, Lx, y, t.data(), p.bound, deltas.data() + std::size_t(order_[k]) * top_columns_);
    }
  }
  std::vector<T> t(max_rows_);
  for (int q = 0; q < top_columns_; ++q)
    for (int p = 0; p < P; ++p) y[top_cols_[q]] -= deltas[std::size_t(p) * top_columns_ + q];
  for (int s : top_) forward(L_, top_slot_.data(), s, Lx, y, t.data(), n - 1, static_cast<T*>(nullptr));
  for (auto s = top_.rbegin(); s != top_.rend(); ++s) backward(L_, *s, Lx, y, t.data());
#pragma omp parallel num_threads(threads)
  {
    std::vector<T> u(max_rows_);
#pragma omp for schedule(dynamic, 1)
    for (int k = 0; k < P; ++k) {
      const Piece& p = pieces_[order_[k]];
      for (int s = p.last; s >= p.first; --s) backward(L_, s, Lx, y, u.data());
    }
  }
}

namespace {
template <class T>
void permuted_solve(const Supernodal& L, const std::vector<double>& b, std::vector<double>& x, auto&& in_place) {
  const std::size_t n = b.size();
  std::vector<T> y(n);
  for (std::size_t i = 0; i < n; ++i) y[i] = static_cast<T>(b[L.perm[i]]);
  in_place(y.data());
  x.resize(n);
  for (std::size_t i = 0; i < n; ++i) x[L.perm[i]] = y[i];
}
}  // namespace

void Tree::solve(const double* Lx, const std::vector<double>& b, std::vector<double>& x, int threads) const {
  permuted_solve<double>(L_, b, x, [&](double* y) { solve_in_place(Lx, y, threads); });
}
void Tree::solve(const float* Lx, const std::vector<double>& b, std::vector<double>& x, int threads) const {
  permuted_solve<float>(L_, b, x, [&](float* y) { solve_in_place(Lx, y, threads); });
}

void Tree::product(const double* Lx, const std::vector<double>& v, std::vector<double>& z) const {
  const int n = L_.n, ns = L_.nsuper;
  std::vector<double> w(n);
  for (int s = 0; s < ns; ++s) {  // w = L^T v
    const int nc = L_.super[s + 1] - L_.super[s], nr = L_.pi[s + 1] - L_.pi[s];
    const double* A = Lx + L_.px[s];
    const int* R = L_.rows + L_.pi[s];
    for (int j = 0; j < nc; ++j) {
      double acc = 0;
      for (int i = j; i < nr; ++i) acc += A[i + j * nr] * v[R[i]];
      w[L_.super[s] + j] = acc;
    }
  }
  z.assign(n, 0.0);
  for (int s = 0; s < ns; ++s) {  // z = L w
    const int nc = L_.super[s + 1] - L_.super[s], nr = L_.pi[s + 1] - L_.pi[s];
    const double* A = Lx + L_.px[s];
    const int* R = L_.rows + L_.pi[s];
    for (int j = 0; j < nc; ++j) {
      const double wj = w[L_.super[s] + j];
      for (int i = j; i < nr; ++i) z[R[i]] += A[i + j * nr] * wj;
    }
  }
}

void Tree::to_single(const double* Lx, float* out, int threads) const {
  const long size = L_.px[L_.nsuper];
#pragma omp parallel for schedule(static) num_threads(std::max(threads, 1))
  for (long k = 0; k < size; ++k) out[k] = static_cast<float>(Lx[k]);
}

}  // namespace lagrain::linalg
