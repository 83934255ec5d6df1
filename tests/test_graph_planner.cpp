// vkdba-test: cpu-only
// The memory planner: live ranges that overlap in time never share bytes, offsets are aligned,
// and reuse makes the arena smaller than the sum of the tensors.
#include <gtest/gtest.h>

#include <functional>
#include <random>

#include "host/common/error.h"
#include "host/graph/planner.h"

using namespace vkdba::graph;

static void expect_disjoint(const std::vector<LiveRange>& r, const MemoryPlan& p) {
  for (size_t i = 0; i < r.size(); ++i)
    for (size_t j = i + 1; j < r.size(); ++j) {
      const bool time = r[i].first <= r[j].last && r[j].first <= r[i].last;
      const bool mem = p.offsets[i] < p.offsets[j] + r[j].bytes && p.offsets[j] < p.offsets[i] + r[i].bytes;
      ASSERT_FALSE(time && mem) << r[i].name << " and " << r[j].name << " share memory while both live";
    }
}

// fn must throw a vkdba::Error whose message contains every needle (the tensors it names).
static void expect_error_naming(const std::function<void()>& fn, const std::vector<std::string>& needles) {
  try {
    fn();
    ADD_FAILURE() << "no error";
  } catch (const vkdba::Error& e) {
    for (const auto& n : needles) EXPECT_NE(std::string(e.what()).find(n), std::string::npos) << e.what();
  }
}

TEST(Planner, ChainReusesTwoSlots) {
  // A chain: each tensor is read only by the next node, so two buffers suffice.
  std::vector<LiveRange> r;
  for (int i = 0; i < 20; ++i) r.push_back({"t" + std::to_string(i), 1000, i, i + 1});
  MemoryPlan p = plan_memory(r);
  verify_plan(r, p);
  expect_disjoint(r, p);
  EXPECT_EQ(p.peak, 2 * 1024u);
  EXPECT_EQ(p.total, 20 * 1024u);
  for (auto o : p.offsets) EXPECT_EQ(o % 256, 0u);
}

TEST(Planner, RandomSchedulesNeverOverlap) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 50; ++trial) {
    std::vector<LiveRange> r;
    const int n = 5 + trial * 4;
    for (int i = 0; i < n; ++i) {
      int a = static_cast<int>(rng() % 100), len = static_cast<int>(rng() % 30);
      uint64_t bytes = 1 + rng() % 100000;
      r.push_back({"t" + std::to_string(i), bytes, a, a + len});
    }
    // Every third trial cuts the arena into chunks that some tensors nearly fill.
    const uint64_t chunk = trial % 3 == 2 ? 256 * 400 : 0;
    MemoryPlan p = plan_memory(r, 256, chunk);
    verify_plan(r, p);
    expect_disjoint(r, p);
    for (size_t i = 0; i < r.size() && chunk; ++i)
      ASSERT_EQ(p.offsets[i] / chunk, (p.offsets[i] + r[i].bytes - 1) / chunk) << r[i].name << " straddles a chunk";
    if (chunk) {
      EXPECT_LE(p.peak, p.total + p.chunks() * 100000);  // at most a tensor's worth lost per chunk
    } else {
      EXPECT_LE(p.peak, p.total);
    }
    // The arena holds at least what is live at the busiest step.
    uint64_t busiest = 0;
    for (int t = 0; t < 130; ++t) {
      uint64_t live = 0;
      for (auto& x : r)
        if (x.first <= t && t <= x.last) live += align_up(x.bytes, 256);
      busiest = std::max(busiest, live);
    }
    EXPECT_GE(p.peak, busiest);
    if (n > 100) {
      EXPECT_LT(p.peak, p.total) << "no reuse at all in trial " << trial;
    }
  }
}

TEST(Planner, VerifyCatchesAConflict) {
  std::vector<LiveRange> r = {{"a", 512, 0, 5}, {"b", 512, 3, 8}};
  MemoryPlan p;
  p.offsets = {0, 256};
  p.peak = 1024;
  expect_error_naming([&] { verify_plan(r, p); }, {"'a'", "'b'"});
  std::vector<LiveRange> bad = {{"c", 10, 4, 2}};
  EXPECT_THROW(plan_memory(bad), vkdba::Error);
  // A chunk boundary inside a tensor, and a tensor larger than a chunk, are both named.
  p.offsets = {0, 768};
  p.chunk = 1024;
  p.peak = 2048;
  expect_error_naming([&] { verify_plan(r, p); }, {"'b'", "straddles"});
  expect_error_naming([] { plan_memory({{"big", 5000, 0, 1}}, 256, 4096); }, {"'big'"});
}

TEST(Planner, TensorsThatWouldStraddleMoveToTheNextChunk) {
  std::vector<LiveRange> r;
  for (int i = 0; i < 12; ++i) r.push_back({"t" + std::to_string(i), 3 * 256, 0, 10});
  MemoryPlan p = plan_memory(r, 256, 1024);
  verify_plan(r, p);
  EXPECT_EQ(p.chunks(), 12u);  // one 768-byte tensor per 1024-byte chunk
  EXPECT_EQ(p.chunk_bytes(11), 768u);
  MemoryPlan q = plan_memory(r, 256, 0);
  EXPECT_EQ(q.peak, 12 * 768u);
  EXPECT_EQ(q.chunks(), 1u);
}
