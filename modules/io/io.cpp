// lagrain.io implementation: stdio writes with every error checked, the rename, the CSV split.
module;
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <unistd.h>
#include <algorithm>
#include <cerrno>
#include <condition_variable>
#include <deque>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>
#include <vector>
#include <fmt/format.h>
module lagrain.io;

namespace fs = std::filesystem;

namespace lagrain::io {

void write_atomic(const fs::path& file, std::string_view bytes) {
  const fs::path tmp = file.string() + ".tmp";
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw std::runtime_error(fmt::format("cannot write {}: {}", tmp.string(), std::strerror(errno)));
  const bool written = bytes.empty() || std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size();
  const int err = errno;
  if (std::fclose(f) != 0 || !written) {
    const int why = written ? errno : err;
    std::remove(tmp.c_str());
    throw std::runtime_error(fmt::format("cannot write {}: {}", tmp.string(), std::strerror(why)));
  }
  std::error_code ec;
  fs::rename(tmp, file, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw std::runtime_error(fmt::format("cannot rename {} to {}: {}", tmp.string(), file.string(), ec.message()));
  }
}

struct Background::Impl {
  std::mutex mutex;
  std::condition_variable changed;
  std::deque<std::function<void()>> jobs;
  std::exception_ptr error;  // the first job's that threw, until rethrown
  bool failed = false;       // a job threw: every later one is dropped
  bool running = false, stop = false;
  int queued = 8;
  std::thread worker;

  void work() {
    std::unique_lock lock(mutex);
    for (;;) {
      changed.wait(lock, [&] { return stop || !jobs.empty(); });
      if (jobs.empty()) return;  // stop, and nothing left
      std::function<void()> job = std::move(jobs.front());
      jobs.pop_front();
      if (failed) {  // a file after the failed one could claim what it lacks (a checkpoint past a lost state)
        lock.unlock();
        job = nullptr;
        lock.lock();
        changed.notify_all();
        continue;
      }
      running = true;
      lock.unlock();
      std::exception_ptr e;
      try {
        job();
      } catch (...) {
        e = std::current_exception();
      }
      job = nullptr;  // its copies go before the next one is taken
      lock.lock();
      if (e && !failed) error = e, failed = true;
      running = false;
      changed.notify_all();
    }
  }
  void rethrow(std::unique_lock<std::mutex>& lock) {
    if (!error) return;
    std::exception_ptr e = error;
    error = nullptr;
    lock.unlock();
    std::rethrow_exception(e);
  }
};

Background::Background(bool threaded, int queued) : impl_(std::make_unique<Impl>()) {
  impl_->queued = std::max(1, queued);
  if (threaded) impl_->worker = std::thread([this] { impl_->work(); });
}

Background::~Background() {
  if (!impl_->worker.joinable()) return;
  {
    std::lock_guard lock(impl_->mutex);
    impl_->stop = true;
  }
  impl_->changed.notify_all();
  impl_->worker.join();
}

void Background::submit(std::function<void()> job) {
  if (!impl_->worker.joinable()) {
    job();
    return;
  }
  std::unique_lock lock(impl_->mutex);
  impl_->rethrow(lock);
  if (impl_->failed) return;  // said once; nothing is written after a failure
  impl_->changed.wait(lock, [&] { return static_cast<int>(impl_->jobs.size()) < impl_->queued; });
  impl_->jobs.push_back(std::move(job));
  impl_->changed.notify_all();
}

void Background::wait() {
  if (!impl_->worker.joinable()) return;
  std::unique_lock lock(impl_->mutex);
  impl_->changed.wait(lock, [&] { return impl_->jobs.empty() && !impl_->running; });
  impl_->rethrow(lock);
}

void remove_temporaries(const fs::path& dir) {
  std::error_code ec;
  std::vector<fs::path> found;  // collected first: removing while iterating invalidates the iterator
  for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
    if (it->path().extension() == ".tmp" && it->is_regular_file(ec)) found.push_back(it->path());
  for (const auto& f : found) fs::remove(f, ec);
}

namespace {

// The process holding a flock on the file of `fd`, from /proc/locks (which names it by device and
// inode), with its command line; "another process" when the kernel does not say.
std::string lock_holder(int fd) {
  struct stat st {};
  if (fstat(fd, &st) != 0) return "another process";
  const std::string inode = fmt::format("{:02x}:{:02x}:{}", major(st.st_dev), minor(st.st_dev), st.st_ino);
  std::ifstream locks("/proc/locks");
  for (std::string line; std::getline(locks, line);) {
    std::istringstream fields(line);
    std::string number, kind, mode, access, pid, where;
    fields >> number >> kind;
    if (kind == "->") continue;  // a waiter, not the holder
    fields >> mode >> access >> pid >> where;
    if (kind != "FLOCK" || where != inode) continue;
    std::string command;
    std::ifstream cmdline("/proc/" + pid + "/cmdline", std::ios::binary);
    for (std::string arg; std::getline(cmdline, arg, '\0');) command += (command.empty() ? "" : " ") + arg;
    return command.empty() ? fmt::format("process {}", pid) : fmt::format("process {} ({})", pid, command);
  }
  return "another process";
}

}  // namespace

FolderLock::FolderLock(const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw std::runtime_error(fmt::format("cannot create {}: {}", dir.string(), ec.message()));
  const fs::path file = dir / lock_file;
  fd_ = open(file.c_str(), O_RDONLY | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw std::runtime_error(fmt::format("cannot open {}: {}", file.string(), std::strerror(errno)));
  if (flock(fd_, LOCK_EX | LOCK_NB) == 0) return;
  const int why = errno;
  const std::string holder = why == EWOULDBLOCK ? lock_holder(fd_) : "";
  close(fd_);
  fd_ = -1;
  if (why != EWOULDBLOCK) throw std::runtime_error(fmt::format("cannot lock {}: {}", file.string(), std::strerror(why)));
  throw FolderBusy(fmt::format("{} is in use by {}; wait for it to end or choose another folder", dir.string(), holder));
}

FolderLock::FolderLock(FolderLock&& other) noexcept : fd_(std::exchange(other.fd_, -1)) {}

FolderLock& FolderLock::operator=(FolderLock&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) close(fd_);
    fd_ = std::exchange(other.fd_, -1);
  }
  return *this;
}

FolderLock::~FolderLock() {
  if (fd_ >= 0) close(fd_);  // closing the last descriptor of the open file releases the flock
}

std::string read_all(const fs::path& file) {
  std::error_code ec;
  // Opening a directory succeeds on Linux; only the read would fail, silently.
  if (fs::is_directory(file, ec)) throw std::runtime_error(fmt::format("cannot read {}: is a directory", file.string()));
  std::ifstream in(file, std::ios::binary);
  if (!in) throw std::runtime_error(fmt::format("cannot read {}", file.string()));
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

namespace {
std::vector<std::string> cells(const std::string& line) {
  std::vector<std::string> out;
  std::size_t from = 0;
  for (std::size_t comma; (comma = line.find(',', from)) != std::string::npos; from = comma + 1)
    out.push_back(line.substr(from, comma - from));
  out.push_back(line.substr(from));
  return out;
}
}  // namespace

std::size_t Csv::column(std::string_view name) const {
  const auto it = std::ranges::find(header, name);
  if (it == header.end()) throw std::runtime_error(fmt::format("{}: no column '{}'", file.string(), name));
  return static_cast<std::size_t>(it - header.begin());
}

Csv read_csv(const fs::path& file) {
  std::istringstream in(read_all(file));
  Csv csv;
  csv.file = file;
  std::string line;
  if (!std::getline(in, line)) throw std::runtime_error(fmt::format("{}: empty, expected a header", file.string()));
  csv.header = cells(line);
  for (int row = 2; std::getline(in, line); ++row) {
    if (line.empty()) continue;
    csv.rows.push_back(cells(line));
    if (csv.rows.back().size() != csv.header.size())
      throw std::runtime_error(fmt::format("{}:{}: {} cells, the header has {}", file.string(), row,
                                           csv.rows.back().size(), csv.header.size()));
  }
  return csv;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

std::uint64_t fnv1a(std::string_view bytes, std::uint64_t seed) {
  for (const unsigned char c : bytes) seed = (seed ^ c) * 0x100000001b3ull;
  return seed;
}

}  // namespace lagrain::io
