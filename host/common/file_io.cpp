#include "host/common/file_io.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "host/common/error.h"

namespace vkdba::io {

static std::string reason() { return std::strerror(errno); }

// write(2) until all is written; false (errno set) on an error or a write that stops short.
static bool write_all(int fd, const char* p, size_t n) {
  while (n > 0) {
    const ssize_t w = ::write(fd, p, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) {
      if (w == 0) errno = ENOSPC;
      return false;
    }
    p += w;
    n -= static_cast<size_t>(w);
  }
  return true;
}

static void sync_dir_of(const std::string& path) {
  std::string dir = std::filesystem::path(path).parent_path().string();
  if (dir.empty()) dir = ".";
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return;  // the rename is done; durability of the name is best effort
  ::fsync(fd);
  ::close(fd);
}

AtomicFile::AtomicFile(std::string path) : path_(std::move(path)), tmp_(path_ + ".tmp") {
  fd_ = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) fail("cannot create ", tmp_, ": ", reason());
}

AtomicFile::~AtomicFile() { abandon(); }

void AtomicFile::abandon() {
  if (fd_ < 0) return;
  ::close(fd_);
  fd_ = -1;
  ::unlink(tmp_.c_str());
}

void AtomicFile::write(const void* data, size_t bytes) {
  if (fd_ < 0) fail("writing ", tmp_, " after it was closed");
  if (!write_all(fd_, static_cast<const char*>(data), bytes)) {
    const std::string why = reason();
    abandon();
    fail("cannot write ", tmp_, " (for ", path_, "): ", why, "; removed it, ", path_, " is unchanged");
  }
}

void AtomicFile::commit() {
  if (fd_ < 0) fail("committing ", tmp_, " after it was closed");
  // Data first, then the name: after a crash the new name never points at unwritten blocks.
  if (::fsync(fd_) != 0 || ::close(fd_) != 0) {
    const std::string why = reason();
    fd_ = -1;
    ::unlink(tmp_.c_str());
    fail("cannot write ", tmp_, " (for ", path_, "): ", why, "; removed it, ", path_, " is unchanged");
  }
  fd_ = -1;
  if (::rename(tmp_.c_str(), path_.c_str()) != 0) {
    const std::string why = reason();
    ::unlink(tmp_.c_str());
    fail("cannot rename ", tmp_, " to ", path_, ": ", why);
  }
  sync_dir_of(path_);
}

void write_file_atomic(const std::string& path, std::string_view data) {
  AtomicFile f(path);
  f.write(data);
  f.commit();
}

AppendFile::AppendFile(std::string path, bool truncate) : path_(std::move(path)) {
  fd_ = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC | (truncate ? O_TRUNC : 0), 0644);
  if (fd_ < 0) fail("cannot open ", path_, " for writing: ", reason());
  size_ = ::lseek(fd_, 0, SEEK_END);
  if (size_ < 0) size_ = 0;  // not seekable (a pipe, /dev/full): nothing to cut back
}

AppendFile::~AppendFile() {
  if (fd_ >= 0) ::close(fd_);
}

AppendFile::AppendFile(AppendFile&& o) noexcept : path_(std::move(o.path_)), fd_(o.fd_), size_(o.size_) { o.fd_ = -1; }

AppendFile& AppendFile::operator=(AppendFile&& o) noexcept {
  if (this != &o) {
    if (fd_ >= 0) ::close(fd_);
    path_ = std::move(o.path_);
    fd_ = o.fd_;
    size_ = o.size_;
    o.fd_ = -1;
  }
  return *this;
}

void AppendFile::write_line(std::string_view line) {
  if (fd_ < 0) fail("writing a line to a log that is not open");
  std::string s(line);
  s += '\n';
  if (!write_all(fd_, s.data(), s.size())) {
    const std::string why = reason();
    // Cut a partly written line off, so the file ends at its last complete line.
    if (::ftruncate(fd_, size_) != 0) {
      // Not a regular file, or the cut failed too: nothing more can be done about it here.
    }
    fail("cannot write to ", path_, ": ", why);
  }
  size_ += static_cast<off_t>(s.size());
}

}  // namespace vkdba::io
