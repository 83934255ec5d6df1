#pragma once
// Checked file writes. Every byte goes through write(2) and every result is checked (close
// and fsync included), so a full disk or a file-size limit stops the caller with an Error
// naming the file and the reason, instead of leaving a cut file behind a quiet return.
#include <sys/types.h>

#include <cstddef>
#include <string>
#include <string_view>

namespace vkdba::io {

// A file written to path + ".tmp" and renamed over path on commit(), after an fsync of the
// file and then of its folder: a crash or a kill leaves the old file or the new one, never
// half of one. A failed write, or destruction without commit(), removes the temporary file.
class AtomicFile {
 public:
  explicit AtomicFile(std::string path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  void write(const void* data, size_t bytes);
  void write(std::string_view s) { write(s.data(), s.size()); }
  void commit();
  const std::string& tmp_path() const { return tmp_; }

 private:
  void abandon();  // closes and removes the temporary file
  std::string path_, tmp_;
  int fd_ = -1;
};

// The whole file at once, atomically (AtomicFile).
void write_file_atomic(const std::string& path, std::string_view data);

// An append-only text file (a JSON-lines log): each line is one write(2). A failed or short
// write cuts the file back to its last complete line and throws, so a reader never sees half
// a line and the caller knows the line is not there.
class AppendFile {
 public:
  AppendFile() = default;
  // truncate: start empty; else append to what is there (created when absent).
  AppendFile(std::string path, bool truncate);
  ~AppendFile();
  AppendFile(AppendFile&& o) noexcept;
  AppendFile& operator=(AppendFile&& o) noexcept;
  void write_line(std::string_view line);  // adds the '\n'
  bool is_open() const { return fd_ >= 0; }

 private:
  std::string path_;
  int fd_ = -1;
  off_t size_ = 0;  // bytes of complete lines
};

}  // namespace vkdba::io
