#include "host/graph/planner.h"

#include <algorithm>
#include <numeric>

#include "host/common/error.h"

namespace vkdba::graph {

uint64_t align_up(uint64_t v, uint64_t a) { return (v + a - 1) / a * a; }

// Whether bytes [lo, lo + n) cross a chunk boundary (never with chunk 0: one arena).
static bool straddles(uint64_t lo, uint64_t n, uint64_t chunk) { return chunk && lo / chunk != (lo + n - 1) / chunk; }

MemoryPlan plan_memory(const std::vector<LiveRange>& ranges, uint64_t align, uint64_t chunk) {
  MemoryPlan plan;
  plan.align = align;
  if (chunk % align) fail("memory plan: chunk of ", chunk, " bytes is not a multiple of the ", align, "-byte alignment");
  plan.chunk = chunk;
  const size_t n = ranges.size();
  plan.offsets.assign(n, 0);
  std::vector<uint64_t> size(n);
  for (size_t i = 0; i < n; ++i) {
    if (ranges[i].last < ranges[i].first)
      fail("memory plan: tensor '", ranges[i].name, "' ends (step ", ranges[i].last, ") before it starts (step ",
           ranges[i].first, ")");
    size[i] = align_up(std::max<uint64_t>(ranges[i].bytes, 1), align);
    if (chunk && size[i] > chunk)
      fail("memory plan: tensor '", ranges[i].name, "' needs ", ranges[i].bytes, " bytes, over the device's allocation limit of ",
           chunk, " bytes: use a smaller batch or input");
    plan.total += size[i];
  }
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  // Largest first; ties by longer life, then by index so the plan is deterministic.
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    if (size[a] != size[b]) return size[a] > size[b];
    return ranges[a].last - ranges[a].first > ranges[b].last - ranges[b].first;
  });
  std::vector<size_t> placed;
  placed.reserve(n);
  std::vector<std::pair<uint64_t, uint64_t>> busy;  // [lo, hi) of placed ranges live at the same time
  for (size_t i : order) {
    busy.clear();
    for (size_t j : placed)
      if (ranges[j].first <= ranges[i].last && ranges[i].first <= ranges[j].last)
        busy.push_back({plan.offsets[j], plan.offsets[j] + size[j]});
    std::sort(busy.begin(), busy.end());
    // A start that would straddle a chunk boundary moves to the boundary.
    auto fit = [&](uint64_t at) { return straddles(at, size[i], chunk) ? (at / chunk + 1) * chunk : at; };
    // Best fit: the smallest gap that holds it, else the end of the busy region.
    uint64_t best = UINT64_MAX, best_gap = UINT64_MAX, cursor = 0;
    for (auto& [lo, hi] : busy) {
      const uint64_t at = fit(cursor);
      if (lo >= at && lo - at >= size[i] && lo - cursor < best_gap) {
        best = at;
        best_gap = lo - cursor;
      }
      cursor = std::max(cursor, hi);
    }
    if (best == UINT64_MAX) best = fit(cursor);
    plan.offsets[i] = best;
    plan.peak = std::max(plan.peak, best + size[i]);
    placed.push_back(i);
  }
  return plan;
}

void verify_plan(const std::vector<LiveRange>& ranges, const MemoryPlan& plan) {
  const size_t n = ranges.size();
  if (plan.offsets.size() != n) fail("memory plan has ", plan.offsets.size(), " offsets for ", n, " tensors");
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return ranges[a].first < ranges[b].first; });
  for (size_t a = 0; a < n; ++a) {
    const size_t i = order[a];
    const uint64_t lo = plan.offsets[i], hi = lo + std::max<uint64_t>(ranges[i].bytes, 1);
    if (lo % plan.align) fail("memory plan: tensor '", ranges[i].name, "' at offset ", lo, " is not ", plan.align, "-byte aligned");
    if (hi > plan.peak) fail("memory plan: tensor '", ranges[i].name, "' ends at byte ", hi, " past the arena of ", plan.peak);
    if (straddles(lo, hi - lo, plan.chunk))
      fail("memory plan: tensor '", ranges[i].name, "' (bytes ", lo, "-", hi, ") straddles two ", plan.chunk, "-byte chunks");
    // Only ranges that start before this one ends can overlap it; order is by start.
    for (size_t b = a + 1; b < n && ranges[order[b]].first <= ranges[i].last; ++b) {
      const size_t j = order[b];
      const uint64_t lo2 = plan.offsets[j], hi2 = lo2 + std::max<uint64_t>(ranges[j].bytes, 1);
      if (lo < hi2 && lo2 < hi)
        fail("memory plan: tensors '", ranges[i].name, "' (steps ", ranges[i].first, "-", ranges[i].last, ", bytes ", lo,
             "-", hi, ") and '", ranges[j].name, "' (steps ", ranges[j].first, "-", ranges[j].last, ", bytes ", lo2, "-",
             hi2, ") are live at the same time in the same memory");
    }
  }
}

}  // namespace vkdba::graph
