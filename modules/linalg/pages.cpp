// Large blocks on transparent huge pages (issue 12). The first touch of a fresh 4-KiB page costs
// about 11 us on this project's (virtualised) machines, twenty times more per byte than a 2-MiB
// page: a static 10^4-grain state took 12 000 page faults, a third of its wall time, half of them
// CHOLMOD's first touch of its 14-MB factor. Blocks of at least big_block bytes, from operator new
// and from CHOLMOD (SuiteSparse_config's allocators), are mapped 2-MiB aligned with
// madvise(MADV_HUGEPAGE), and up to cache_limit bytes of freed ones are kept for the next request
// of the same size (GMRES's and the evaluations' vectors) instead of being faulted in again.
// A plain translation unit: the replaceable allocation functions belong to the global module.
// Sanitizer builds keep the library's allocator, which they instrument.
#include <malloc.h>
#include <sys/mman.h>
#include <unistd.h>
#include <SuiteSparse_config.h>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <new>

#if defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(memory_sanitizer) || __has_feature(thread_sanitizer)
#define LAGRAIN_SYSTEM_ALLOCATOR 1
#endif
#endif
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define LAGRAIN_SYSTEM_ALLOCATOR 1
#endif

#ifndef LAGRAIN_SYSTEM_ALLOCATOR
namespace {

constexpr std::size_t huge_page = std::size_t(2) << 20;
constexpr std::size_t big_block = std::size_t(1) << 20;    // smaller ones: malloc's own reuse serves
constexpr std::size_t cache_limit = std::size_t(512) << 20;  // resident but unused, at most
constexpr int max_live = 8192, max_cached = 64;

struct Block {
  void* p;
  std::size_t bytes;  // mapped: a multiple of huge_page
};

// Fixed tables, no allocation of their own (operator new calls in here); constant-initialised, so
// usable from the first static constructor to the last destructor.
struct Pages {
  std::mutex mutex;
  Block live[max_live];
  int live_count = 0;
  Block cached[max_cached];  // oldest first
  int cached_count = 0;
  std::size_t cached_bytes = 0;
  Block warm{nullptr, 0};  // faulted in ahead (lagrain_pages_warm): blocks of warm_min up are cut from its front
};
constexpr std::size_t warm_min = std::size_t(16) << 20;
constinit Pages pages{};

// malloc's heap on huge pages too (operator new's blocks below big_block, and the C libraries'
// below 32 MiB: cairo's and pixman's images, libpng's rows): one arena for every thread (the main
// one, which is advised), grown in steps of heap_step, never trimmed, and each new stretch advised
// as it appears.
constexpr std::size_t heap_step = std::size_t(64) << 20;
std::uintptr_t advised_end = 0;  // under pages.mutex

void advise_heap() {
  const auto end = reinterpret_cast<std::uintptr_t>(sbrk(0));
  if (end <= advised_end) return;
  const std::uintptr_t from = (advised_end + huge_page - 1) & ~(huge_page - 1);
  if (end > from) madvise(reinterpret_cast<void*>(from), end - from, MADV_HUGEPAGE);
  advised_end = end;
}

struct HeapSetup {
  HeapSetup() {
    mallopt(M_ARENA_MAX, 1);
    mallopt(M_MMAP_THRESHOLD, 32 << 20);  // glibc's largest
    mallopt(M_TRIM_THRESHOLD, static_cast<int>(std::size_t(1) << 30));
    mallopt(M_TOP_PAD, static_cast<int>(heap_step));
    // The libraries' constructors made the heap already, its top chunk in the stretch below the
    // first 2-MiB boundary, where THP cannot reach: up to 2 MiB of 4-KiB faults, 440 of a static
    // 10^4 state's 2 000. A block filling that stretch, kept and never touched past its header,
    // starts every later allocation at the boundary; the heap's growth from there is advised.
    // It ends 48 bytes short of the boundary: malloc writes the next chunk's header before the
    // advice, and one 4-KiB page above the boundary would keep its 2 MiB off huge pages.
    const std::uintptr_t top = reinterpret_cast<std::uintptr_t>(sbrk(0)) - mallinfo2().keepcost;
    const std::uintptr_t boundary = (top + 128 + huge_page - 1) & ~(huge_page - 1);
    [[maybe_unused]] static void* const filler = std::malloc(boundary - top - 64);
    std::lock_guard lock(pages.mutex);
    advised_end = boundary;
    advise_heap();
  }
};

void* map(std::size_t bytes) {
  void* p = mmap(nullptr, bytes + huge_page, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (p == MAP_FAILED) return nullptr;
  const auto a = reinterpret_cast<std::uintptr_t>(p), b = (a + huge_page - 1) & ~(huge_page - 1);
  if (b > a) munmap(p, b - a);
  if (a + huge_page > b) munmap(reinterpret_cast<void*>(b + bytes), a + huge_page - b);
  madvise(reinterpret_cast<void*>(b), bytes, MADV_HUGEPAGE);  // a hint: without THP, plain pages
  return reinterpret_cast<void*>(b);
}

// A block of at least n bytes, 2-MiB aligned; `fresh` says it is zero (not from the cache).
void* allocate(std::size_t n, bool& fresh) {
  if (n > (std::size_t(1) << 50)) return nullptr;
  const std::size_t bytes = (n + huge_page - 1) & ~(huge_page - 1);
  {
    std::lock_guard lock(pages.mutex);
    advise_heap();
    if (pages.live_count == max_live) return nullptr;
    for (int i = pages.cached_count - 1; i >= 0; --i)
      if (pages.cached[i].bytes == bytes) {
        const Block b = pages.cached[i];
        for (int j = i; j + 1 < pages.cached_count; ++j) pages.cached[j] = pages.cached[j + 1];
        --pages.cached_count;
        pages.cached_bytes -= bytes;
        pages.live[pages.live_count++] = b;
        fresh = false;
        return b.p;
      }
  }
  {
    std::lock_guard lock(pages.mutex);
    if (bytes >= warm_min && pages.warm.bytes >= bytes && pages.live_count < max_live) {
      void* p = pages.warm.p;
      pages.warm = {static_cast<char*>(p) + bytes, pages.warm.bytes - bytes};
      pages.live[pages.live_count++] = {p, bytes};
      fresh = true;  // zero: warmed by writing zeros
      return p;
    }
  }
  void* p = map(bytes);
  if (!p) return nullptr;
  std::lock_guard lock(pages.mutex);
  if (pages.live_count == max_live) {
    munmap(p, bytes);
    return nullptr;
  }
  pages.live[pages.live_count++] = {p, bytes};
  fresh = true;
  return p;
}

// The mapped size of p if it is one of ours, else 0.
std::size_t mapped(void* p) {
  if (reinterpret_cast<std::uintptr_t>(p) & (huge_page - 1)) return 0;  // ours are aligned: most frees stop here
  std::lock_guard lock(pages.mutex);
  for (int i = 0; i < pages.live_count; ++i)
    if (pages.live[i].p == p) return pages.live[i].bytes;
  return 0;
}

// Releases p if it is ours (into the cache, or unmapped); false if it is malloc's.
bool release(void* p) {
  if (reinterpret_cast<std::uintptr_t>(p) & (huge_page - 1)) return false;
  Block b{nullptr, 0}, evicted[max_cached];
  int n_evicted = 0;
  {
    std::lock_guard lock(pages.mutex);
    int i = 0;
    while (i < pages.live_count && pages.live[i].p != p) ++i;
    if (i == pages.live_count) return false;
    b = pages.live[i];
    pages.live[i] = pages.live[--pages.live_count];
    if (b.bytes <= cache_limit) {
      while (pages.cached_count > 0 && (pages.cached_count == max_cached || pages.cached_bytes + b.bytes > cache_limit)) {
        evicted[n_evicted++] = pages.cached[0];
        pages.cached_bytes -= pages.cached[0].bytes;
        for (int j = 0; j + 1 < pages.cached_count; ++j) pages.cached[j] = pages.cached[j + 1];
        --pages.cached_count;
      }
      pages.cached[pages.cached_count++] = b;
      pages.cached_bytes += b.bytes;
      b.p = nullptr;
    }
  }
  for (int i = 0; i < n_evicted; ++i) munmap(evicted[i].p, evicted[i].bytes);
  if (b.p) munmap(b.p, b.bytes);
  return true;
}

void* big_or_malloc(std::size_t n) {
  bool fresh = false;
  if (n >= big_block)
    if (void* p = allocate(n, fresh)) return p;
  return std::malloc(n ? n : 1);
}

void big_or_free(void* p) {
  if (p && !release(p)) std::free(p);
}

void* throwing_new(std::size_t n) {
  for (;;) {
    if (void* p = big_or_malloc(n)) return p;
    const std::new_handler h = std::get_new_handler();
    if (!h) throw std::bad_alloc();
    h();
  }
}

void* aligned_new(std::size_t n, std::size_t align) {
  if (align <= huge_page && n >= big_block) {
    bool fresh = false;
    if (void* p = allocate(n, fresh)) return p;
  }
  for (;;) {
    const std::size_t rounded = (n + align - 1) / align * align;
    if (void* p = std::aligned_alloc(align, rounded ? rounded : align)) return p;
    const std::new_handler h = std::get_new_handler();
    if (!h) throw std::bad_alloc();
    h();
  }
}

// CHOLMOD's allocators (SuiteSparse_config): the factor, the transposes and the workspaces.
void* ss_malloc(std::size_t n) { return big_or_malloc(n); }

void* ss_calloc(std::size_t count, std::size_t size) {
  if (size != 0 && count > SIZE_MAX / size) return nullptr;
  const std::size_t n = count * size;
  bool fresh = false;
  if (n >= big_block)
    if (void* p = allocate(n, fresh)) {
      if (!fresh) std::memset(p, 0, n);
      return p;
    }
  return std::calloc(count ? count : 1, size ? size : 1);
}

void* ss_realloc(void* p, std::size_t n) {
  const std::size_t old = p ? mapped(p) : 0;
  if (old == 0) return std::realloc(p, n);
  if (n <= old && n >= big_block) return p;
  void* q = big_or_malloc(n);
  if (!q) return nullptr;
  std::memcpy(q, p, n < old ? n : old);
  release(p);
  return q;
}

}  // namespace

// A fresh page's first touch is the host's work on this project's virtualised machines (0.67 GB/s,
// 11 GB/s for pages freed a moment before): the sparse solver has `bytes` mapped and faulted in, front
// first, by a thread of idle priority while METIS runs, for the factor and its single-precision copy
// to come (sparse.cpp). It stops when `stop` is set; the pages it did not reach fault in on use.
extern "C" void lagrain_pages_warm(std::size_t bytes, const std::atomic<bool>* stop) {
  bytes = (bytes + huge_page - 1) & ~(huge_page - 1);
  // Mapped with room to spare, so a block a little larger than the guess still comes from here (the
  // rest of its pages fault on use); only the guess is touched, so resident memory grows by no more.
  const std::size_t reserved = bytes + (bytes / 2 & ~(huge_page - 1));
  char* p = bytes ? static_cast<char*>(map(reserved)) : nullptr;
  if (!p) return;
  for (std::size_t at = 0; at < bytes && !stop->load(std::memory_order_relaxed); at += huge_page)
    for (std::size_t page = at; page < at + huge_page; page += 4096) static_cast<volatile char*>(p)[page] = 0;
  Block old{nullptr, 0};
  {
    std::lock_guard lock(pages.mutex);
    old = pages.warm;
    pages.warm = {p, reserved};
  }
  if (old.p) munmap(old.p, old.bytes);
}

// Returns what is left of the warmed pages.
extern "C" void lagrain_pages_cool() {
  Block old{nullptr, 0};
  {
    std::lock_guard lock(pages.mutex);
    old = pages.warm;
    pages.warm = {nullptr, 0};
  }
  if (old.p) munmap(old.p, old.bytes);
}

// Called by the sparse solver before each cholmod_start (lagrain.linalg, sparse.cpp).
extern "C" void lagrain_pages_for_cholmod() {
  static std::once_flag once;
  std::call_once(once, [] {
    SuiteSparse_config.malloc_func = ss_malloc;
    SuiteSparse_config.calloc_func = ss_calloc;
    SuiteSparse_config.realloc_func = ss_realloc;
    SuiteSparse_config.free_func = big_or_free;
  });
}

HeapSetup heap_setup [[gnu::init_priority(101)]];
void* operator new(std::size_t n) { return throwing_new(n); }
void* operator new[](std::size_t n) { return throwing_new(n); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return throwing_new(n);
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return throwing_new(n);
  } catch (...) {
    return nullptr;
  }
}
void* operator new(std::size_t n, std::align_val_t a) { return aligned_new(n, static_cast<std::size_t>(a)); }
void* operator new[](std::size_t n, std::align_val_t a) { return aligned_new(n, static_cast<std::size_t>(a)); }
void* operator new(std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  try {
    return aligned_new(n, static_cast<std::size_t>(a));
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  try {
    return aligned_new(n, static_cast<std::size_t>(a));
  } catch (...) {
    return nullptr;
  }
}
void operator delete(void* p) noexcept { big_or_free(p); }
void operator delete[](void* p) noexcept { big_or_free(p); }
void operator delete(void* p, std::size_t) noexcept { big_or_free(p); }
void operator delete[](void* p, std::size_t) noexcept { big_or_free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { big_or_free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { big_or_free(p); }
void operator delete(void* p, std::align_val_t) noexcept { big_or_free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { big_or_free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { big_or_free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { big_or_free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { big_or_free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { big_or_free(p); }
#else
extern "C" void lagrain_pages_for_cholmod() {}
extern "C" void lagrain_pages_warm(std::size_t, const std::atomic<bool>*) {}
extern "C" void lagrain_pages_cool() {}
#endif
