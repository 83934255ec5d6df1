#pragma once
// A terminal progress bar for long work: "label [#####.....] 42/100 12.3 it/s ETA 0:05 extra"
// (the rate and ETA from the pace after the first item, "?" until there is one).
// Redraws at most 10 times a second; on a non-terminal (a log file, a pipe) it prints a plain
// line every 5% instead, so a long job shows its progress there too.
#include <chrono>
#include <cstdint>
#include <string>

namespace vkdba {

class Progress {
 public:
  // start: work done before (a resumed run's steps): the rate and ETA count only what follows.
  Progress(std::string label, int64_t total, int64_t start = 0, std::string unit = "it");
  ~Progress();
  void update(int64_t done, const std::string& extra = "");
  void set_total(int64_t total);  // a better estimate of the total, e.g. from a time limit
  void finish(const std::string& extra = "");

 private:
  void draw(bool final_line);
  std::string label_, unit_, extra_;
  int64_t total_, start_done_, done_, first_done_ = 0;
  bool tty_, finished_ = false, updated_ = false;
  int last_step_ = -1;  // the last 5% step a non-terminal line was printed at
  std::chrono::steady_clock::time_point start_, last_draw_, first_;
};

}  // namespace vkdba
