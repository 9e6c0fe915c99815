// Large blocks on huge pages (modules/linalg/pages.cpp): CHOLMOD's allocators through
// SuiteSparse_config keep calloc's zeros and realloc's contents when a block comes back from the
// cache of freed ones (the failure a reuse invites), and operator new hands out 2-MiB-aligned big
// blocks that are reused, not faulted in again (sanitizer builds keep the library allocator).
#include <catch2/catch.hpp>
#include <SuiteSparse_config.h>
#include <cstdint>
#include <cstring>
#include <new>
#include <vector>

extern "C" void lagrain_pages_for_cholmod();

#if defined(__has_feature)
#if __has_feature(address_sanitizer)
#define LAGRAIN_TEST_SYSTEM_ALLOCATOR 1
#endif
#endif

TEST_CASE("CholmodsBigBlocksComeBackZeroedFromCallocAndWholeFromRealloc", "[pages]") {
  lagrain_pages_for_cholmod();
  const std::size_t n = (std::size_t(3) << 20) + 123;  // above the big-block size, not a page multiple
  auto* a = static_cast<unsigned char*>(SuiteSparse_config.malloc_func(n));
  REQUIRE(a);
  std::memset(a, 0xab, n);
  SuiteSparse_config.free_func(a);
  // The same size again: the cached (dirty) block must come back as zeros from calloc.
  auto* z = static_cast<unsigned char*>(SuiteSparse_config.calloc_func(n, 1));
  REQUIRE(z);
  std::size_t nonzero = 0;
  for (std::size_t i = 0; i < n; ++i) nonzero += z[i] != 0;
  CHECK(nonzero == 0);
  // Grown and shrunk: the contents survive, big or small on either side.
  for (std::size_t i = 0; i < n; ++i) z[i] = static_cast<unsigned char>(i * 7);
  auto* g = static_cast<unsigned char*>(SuiteSparse_config.realloc_func(z, 3 * n));
  REQUIRE(g);
  std::size_t wrong = 0;
  for (std::size_t i = 0; i < n; ++i) wrong += g[i] != static_cast<unsigned char>(i * 7);
  CHECK(wrong == 0);
  auto* s = static_cast<unsigned char*>(SuiteSparse_config.realloc_func(g, 1000));
  REQUIRE(s);
  for (std::size_t i = 0; i < 1000; ++i) wrong += s[i] != static_cast<unsigned char>(i * 7);
  CHECK(wrong == 0);
  SuiteSparse_config.free_func(s);
#ifndef LAGRAIN_TEST_SYSTEM_ALLOCATOR  // ASan's calloc aborts there instead
  CHECK(SuiteSparse_config.calloc_func(SIZE_MAX / 2, 4) == nullptr);  // count * size overflows: refused
#endif
}

TEST_CASE("BigVectorsAreHugePageAlignedAndTheirBlocksReused", "[pages]") {
  const std::size_t n = std::size_t(5) << 20;  // 40 MB of doubles
  const void* first = nullptr;
  {
    std::vector<double> v(n, 1.0);
    first = v.data();
    CHECK(v[n - 1] == 1.0);
  }
  std::vector<double> w(n, 2.0);  // the same size: the freed block, rewritten
  CHECK(w[0] == 2.0);
  CHECK(w[n - 1] == 2.0);
  std::vector<char> small(1000, 'x');
  CHECK(small[999] == 'x');
#ifndef LAGRAIN_TEST_SYSTEM_ALLOCATOR
  CHECK(reinterpret_cast<std::uintptr_t>(w.data()) % (std::uintptr_t(2) << 20) == 0);
  CHECK(static_cast<const void*>(w.data()) == first);
#endif
  // Aligned and nothrow forms go through the same blocks and come back.
  void* p = ::operator new(n, std::align_val_t(4096));
  CHECK(reinterpret_cast<std::uintptr_t>(p) % 4096 == 0);
  ::operator delete(p, std::align_val_t(4096));
  void* q = ::operator new(n, std::nothrow);
  CHECK(q != nullptr);
  ::operator delete(q);
}
