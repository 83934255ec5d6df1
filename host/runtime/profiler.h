#pragma once
// Per-dispatch timings from GPU timestamps, labelled with kernel name, shape, FLOP and bytes.
// Output: a table aggregated by (kernel, shape) and a Chrome-trace JSON (Perfetto opens it).
#include <cstdint>
#include <string>
#include <vector>

namespace vkdba {

struct ProfileEvent {
  std::string kernel, shape;
  double flops = 0, bytes = 0;
  double start_us = 0, dur_us = 0;  // device time, relative to the first event
};

class Profiler {
 public:
  void add(ProfileEvent e) { events_.push_back(std::move(e)); }
  void clear() { events_.clear(); }
  const std::vector<ProfileEvent>& events() const { return events_; }
  double total_ms() const;
  // count, total ms, mean us, % of total, GFLOP/s, GB/s per (kernel, shape), slowest first.
  std::string table(size_t max_rows = 40) const;
  std::string chrome_trace_json() const;
  void write_chrome_trace(const std::string& path) const;

 private:
  std::vector<ProfileEvent> events_;
};

}  // namespace vkdba
