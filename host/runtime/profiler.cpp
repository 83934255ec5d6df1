#include "host/runtime/profiler.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "host/common/error.h"

namespace vkdba {

double Profiler::total_ms() const {
  double t = 0;
  for (auto& e : events_) t += e.dur_us;
  return t / 1000.0;
}

std::string Profiler::table(size_t max_rows) const {
  struct Row { std::string kernel, shape; int count = 0; double us = 0, flops = 0, bytes = 0; };
  std::map<std::pair<std::string, std::string>, Row> rows;
  for (auto& e : events_) {
    Row& r = rows[{e.kernel, e.shape}];
    r.kernel = e.kernel;
    r.shape = e.shape;
    r.count++;
    r.us += e.dur_us;
    r.flops += e.flops;
    r.bytes += e.bytes;
  }
  std::vector<Row> v;
  for (auto& [k, r] : rows) v.push_back(r);
  std::sort(v.begin(), v.end(), [](auto& a, auto& b) { return a.us > b.us; });
  const double total = std::max(1e-9, total_ms() * 1000.0);
  std::string out;
  char line[512];
  std::snprintf(line, sizeof line, "%-28s %-26s %6s %10s %10s %6s %9s %8s\n", "kernel", "shape", "count",
                "total ms", "mean us", "%", "GFLOP/s", "GB/s");
  out += line;
  size_t shown = 0;
  for (auto& r : v) {
    if (shown++ == max_rows) {
      out += "  ... " + std::to_string(v.size() - max_rows) + " more rows\n";
      break;
    }
    double s = r.us * 1e-6;
    std::snprintf(line, sizeof line, "%-28.28s %-26.26s %6d %10.3f %10.1f %6.1f %9.2f %8.2f\n", r.kernel.c_str(),
                  r.shape.c_str(), r.count, r.us / 1000.0, r.us / r.count, 100.0 * r.us / total,
                  s > 0 ? r.flops / s * 1e-9 : 0.0, s > 0 ? r.bytes / s * 1e-9 : 0.0);
    out += line;
  }
  std::snprintf(line, sizeof line, "%-28s %-26s %6zu %10.3f\n", "total", "", events_.size(), total / 1000.0);
  out += line;
  return out;
}

std::string Profiler::chrome_trace_json() const {
  nlohmann::json ev = nlohmann::json::array();
  for (auto& e : events_)
    ev.push_back({{"name", e.kernel}, {"cat", "dispatch"}, {"ph", "X"}, {"pid", 1}, {"tid", 1},
                  {"ts", e.start_us}, {"dur", e.dur_us},
                  {"args", {{"shape", e.shape}, {"flops", e.flops}, {"bytes", e.bytes}}}});
  nlohmann::json j = {{"traceEvents", ev}, {"displayTimeUnit", "ms"}};
  return j.dump();
}

void Profiler::write_chrome_trace(const std::string& path) const {
  std::ofstream f(path);
  if (!f) fail("cannot write trace file ", path);
  f << chrome_trace_json();
}

}  // namespace vkdba
