#pragma once
// Test support for files: a full disk without root, and whole-file reads and writes.
#include <sys/resource.h>

#include <filesystem>
#include <string>

namespace vkdba::testing {

// Every regular file this process writes stops growing at `bytes` (writes past it fail with
// EFBIG, "File too large"): a full disk, without root, until destroyed.
class FileSizeLimit {
 public:
  explicit FileSizeLimit(rlim_t bytes);
  ~FileSizeLimit();
  FileSizeLimit(const FileSizeLimit&) = delete;
  FileSizeLimit& operator=(const FileSizeLimit&) = delete;

 private:
  rlimit old_{};
};

std::string slurp(const std::filesystem::path& path);
void spit(const std::filesystem::path& path, const std::string& bytes);

}  // namespace vkdba::testing
