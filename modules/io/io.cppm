// lagrain.io — the one file layer every module writes and reads through: whole files written to a
// temporary name and renamed (a killed run never leaves a torn file), whole files read back, CSV
// text split into cells, and the small numeric helpers several commands share. Imports nothing,
// so render (which knows no mechanics) and output can both use it.
module;
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>
export module lagrain.io;

export namespace lagrain::io {

// Writes bytes to file atomically (FILE.tmp, then rename); throws std::runtime_error naming the
// path on any failure, and leaves no temporary behind.
void write_atomic(const std::filesystem::path& file, std::string_view bytes);

// Jobs run in the order given on one thread of their own (a run's files, formatted and written
// while the path goes on), or at once in the caller when not `threaded`. A job's exception is kept
// and rethrown by the next submit() or by wait(), which returns once every job submitted has run;
// the jobs after a failed one are dropped, and so are those submitted after it, as they would never
// be submitted in the caller (a file written after the failed one could claim what it lacks: a
// checkpoint past a state that was not written, which --resume would then skip). Each file is whole
// or absent. submit() waits while `queued` jobs are pending, so the jobs' copies of a state never
// pile up. The destructor waits, saying nothing.
class Background {
 public:
  explicit Background(bool threaded, int queued = 8);
  ~Background();
  Background(const Background&) = delete;
  Background& operator=(const Background&) = delete;
  void submit(std::function<void()> job);
  void wait();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Removes the temporaries (*.tmp) write_atomic leaves when the process is killed between writing and
// renaming; they are never a file of the run, so a fresh or resumed run sweeps them away first.
void remove_temporaries(const std::filesystem::path& dir);

// One command per folder: an advisory lock (flock) on DIR/.lock, held while the object lives. The
// kernel drops it when the process dies, so a killed run never leaves a stale lock; the file itself
// stays, empty, and is never written.
class FolderBusy : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
class FolderLock {
 public:
  FolderLock() = default;  // holds nothing
  // Creates dir (and its parents) if needed, then locks it without waiting. Throws FolderBusy
  // ("DIR is in use by process PID (its command line)") when another lock holds it, in this process
  // or another, and std::runtime_error naming the path when the folder or file cannot be made.
  explicit FolderLock(const std::filesystem::path& dir);
  FolderLock(FolderLock&& other) noexcept;
  FolderLock& operator=(FolderLock&& other) noexcept;
  ~FolderLock();

 private:
  int fd_ = -1;
};
// The lock file's name in a locked folder.
inline constexpr std::string_view lock_file = ".lock";

// The whole file; throws std::runtime_error naming it if it cannot be read (or is a directory).
std::string read_all(const std::filesystem::path& file);

// A CSV file as text cells: the header's names and every row after it (empty lines skipped).
struct Csv {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  // Index of a header name; throws std::runtime_error naming the file when it is missing.
  std::size_t column(std::string_view name) const;
  std::filesystem::path file;  // for messages
};
// Reads FILE; throws std::runtime_error naming the file when it cannot be read, and "FILE:LINE"
// for a row whose cell count differs from the header's.
Csv read_csv(const std::filesystem::path& file);

// The median of v (the upper one of an even count); 0 for an empty v.
double median(std::vector<double> v);

// FNV-1a, 64 bits: a checksum and fingerprint written by hand (no dependency), chained by `seed`.
inline constexpr std::uint64_t fnv_offset = 0xcbf29ce484222325ull;
std::uint64_t fnv1a(std::string_view bytes, std::uint64_t seed = fnv_offset);

}  // namespace lagrain::io
