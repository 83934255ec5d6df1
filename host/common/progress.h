#pragma once
// A terminal progress bar for long work: "label [#####.....] 42/100 12.3 it/s ETA 0:05 extra".
// Redraws at most 10 times a second; on a non-terminal it prints a line every 10%.
#include <chrono>
#include <cstdint>
#include <string>

namespace vkdba {

class Progress {
 public:
  Progress(std::string label, int64_t total);
  ~Progress();
  void update(int64_t done, const std::string& extra = "");
  void finish(const std::string& extra = "");

 private:
  void draw(bool final_line);
  std::string label_, extra_;
  int64_t total_, done_ = 0;
  bool tty_, finished_ = false;
  int last_decile_ = -1;
  std::chrono::steady_clock::time_point start_, last_draw_;
};

}  // namespace vkdba
