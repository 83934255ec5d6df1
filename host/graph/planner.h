#pragma once
// Liveness-based memory planning: every activation and gradient of a training step is an
// interval [first, last] of schedule steps and a byte size; the planner packs them into one
// arena so that two tensors whose intervals overlap never share a byte. Greedy by size (the
// largest tensors are placed first, each in the lowest gap left free by the already placed
// tensors that are live at the same time), as TFLite's and XLA's heap simulators do. A device
// caps one allocation (lavapipe: 2 GiB, less than the paper preset's BA step needs), so the
// arena may be cut into chunks of at most `chunk` bytes, one buffer each, that no tensor
// straddles.
#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

namespace vkdba::graph {

struct LiveRange {
  std::string name;
  uint64_t bytes = 0;
  int first = 0, last = 0;  // inclusive schedule steps
};

struct MemoryPlan {
  std::vector<uint64_t> offsets;  // one per range, multiples of `align`
  uint64_t peak = 0;              // arena size
  uint64_t total = 0;             // sum of the aligned sizes (what no reuse would cost)
  uint64_t align = 256;
  uint64_t chunk = 0;             // 0: one buffer; else offset / chunk picks the buffer
  size_t chunks() const { return chunk ? static_cast<size_t>((peak + chunk - 1) / chunk) : 1; }
  uint64_t chunk_bytes(size_t k) const { return chunk ? std::min(chunk, peak - k * chunk) : peak; }
};

uint64_t align_up(uint64_t v, uint64_t a);

// chunk: 0 for one arena, else a multiple of align that every tensor fits in (a tensor larger
// than the chunk is an error naming it).
MemoryPlan plan_memory(const std::vector<LiveRange>& ranges, uint64_t align = 256, uint64_t chunk = 0);

// Throws vkdba::Error naming both tensors when two ranges live at the same time overlap in
// memory, or a range leaves the arena, straddles two chunks or is misaligned.
void verify_plan(const std::vector<LiveRange>& ranges, const MemoryPlan& plan);

}  // namespace vkdba::graph
