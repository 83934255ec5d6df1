// The runtime itself: hazard tracking, refused dispatches, limits, submit splitting, the
// profiler's output, the arena, device selection and safetensors.
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>

#include "host/common/safetensors.h"
#include "kernels/basic.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class Runtime : public VkTest {};

TEST_F(Runtime, BarriersOnlyWhereHazards) {
  Tensor a = make_tensor(dev, {100}, "a"), b = make_tensor(dev, {100}, "b"), c = make_tensor(dev, {100}, "c");
  bool prof = dev.profiling();
  dev.set_profiling(false);
  Recorder rec(dev);
  ops::fill(rec, a, 1);  // independent writes: no barrier between them
  ops::fill(rec, b, 2);
  ops::fill(rec, c, 3);
  EXPECT_EQ(rec.barriers(), 0u);
  ops::axpby(rec, 1, a, 1, b, c);  // reads a, b (RAW) and rewrites c (WAW): one barrier
  EXPECT_EQ(rec.barriers(), 1u);
  ops::fill(rec, a, 5);  // WAR on a: one more
  EXPECT_EQ(rec.barriers(), 2u);
  // Disjoint sub-views of one buffer are independent.
  Tensor big = make_tensor(dev, {256}, "big");
  ops::fill(rec, big.view(0, {64}), 1);
  ops::fill(rec, big.view(128, {64}), 2);
  EXPECT_EQ(rec.barriers(), 2u);
  rec.run();
  dev.set_profiling(prof);
  for (float v : c.download()) EXPECT_EQ(v, 3.0f);
  for (float v : a.download()) EXPECT_EQ(v, 5.0f);
}

TEST_F(Runtime, MissingBindingIsRefused) {
  Tensor x = make_tensor(dev, {10}, "x"), y = make_tensor(dev, {10}, "y");
  Recorder rec(dev);
  struct { uint32_t n; float a, b; } p{10, 1, 1};
  try {
    rec.dispatch("eltwise", {in(x), out(y)}, p, {1, 1, 1}, {0});  // the shader has 3 bindings
    FAIL() << "a dispatch with a missing binding was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("declares 3"), std::string::npos) << e.what();
  }
  // A storage tensor passed where the shader reads a texel buffer is refused as well.
  EXPECT_THROW(rec.dispatch("copy", {in(x), out(y)}, uint32_t{10}, {1, 1, 1}), Error);
  EXPECT_THROW(rec.dispatch("no_such_shader", {}, Push{}, {1, 1, 1}), Error);
}

TEST_F(Runtime, OversizedBindingNamesTheTensor) {
  // The limit forced small (as VKDBA_MAX_BINDING_BYTES does): a raw dispatch over it is refused
  // naming the tensor and the limit; the op itself splits its work (tests/test_split.cpp).
  struct Restore {
    Device& d;
    ~Restore() { d.set_binding_limit(0); }
  } restore{dev};
  dev.set_binding_limit(4096);
  const uint64_t limit = dev.info().max_storage_range;
  ASSERT_EQ(limit, 4096u);
  Tensor big = make_tensor(dev, {2048}, "huge_activation");
  Recorder rec(dev);
  try {
    struct { uint32_t n; float v; } p{2048, 0};
    rec.dispatch("fill", {out(big)}, p, groups_1d(dev, 2048, 256));
    FAIL() << "an over-limit binding was accepted";
  } catch (const Error& e) {
    std::string m = e.what();
    EXPECT_NE(m.find("huge_activation"), std::string::npos) << m;
    EXPECT_NE(m.find(std::to_string(limit)), std::string::npos) << m;
  }
  ops::fill(rec, big, 3);
  rec.run();
  for (float v : big.download()) ASSERT_EQ(v, 3.0f);
}

TEST_F(Runtime, TooLargeAllocationIsAClearError) {
  const uint64_t max_alloc = dev.info().max_alloc;
  if (max_alloc == 0 || max_alloc > (64ull << 30)) GTEST_SKIP() << "no allocation limit to exceed";
  try {
    make_tensor(dev, {static_cast<int64_t>(max_alloc / 4 + 1024)}, "giant_cost_volume");
    FAIL() << "an over-limit allocation was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("giant_cost_volume"), std::string::npos) << e.what();
  }
}

TEST_F(Runtime, SplitSubmitsKeepOrder) {
  RecorderOptions o;
  o.max_dispatches_per_submit = 7;
  Tensor x = make_tensor(dev, {333}, "x"), one = make_tensor(dev, {333}, "one");
  Recorder rec(dev, o);
  ops::fill(rec, one, 1);
  for (int i = 0; i < 50; ++i) ops::axpby(rec, 1, one, 1, x, x);
  rec.run();
  EXPECT_GE(rec.submits(), 7u);
  for (float v : x.download()) ASSERT_EQ(v, 50.0f);
}

// A replayable recording, split over several submits, runs again on new contents of its
// tensors; it takes no more commands once run, and a plain recording cannot be replayed.
TEST_F(Runtime, ReplayedRecordingRunsOnNewContents) {
  RecorderOptions o;
  o.max_dispatches_per_submit = 3;
  o.replayable = true;
  Tensor a = make_tensor(dev, {1000}, "a"), b = make_tensor(dev, {1000}, "b"), c = make_tensor(dev, {1000}, "c");
  Tensor s = make_tensor(dev, {1}, "s");
  b.upload(std::vector<float>(1000, 2.0f));
  a.upload(std::vector<float>(1000, 1.0f));  // before recording: full chunks are submitted as it goes
  Recorder rec(dev, o);
  for (int i = 0; i < 4; ++i) ops::axpby(rec, 1, a, 1, b, c);  // c = a + b, four times: two submits
  ops::axpby(rec, 3, c, 0, b, c);                              // c = 3 (a + b)
  ops::reduce(rec, c, s, ops::ReduceOp::Sum);
  rec.run();
  EXPECT_EQ(s.download()[0], 9000.0f);
  const size_t submits = rec.submits();
  EXPECT_GE(submits, 2u);
  for (float v : {5.0f, -2.0f}) {
    a.upload(std::vector<float>(1000, v));
    rec.replay();
    EXPECT_EQ(s.download()[0], 3000.0f * (v + 2.0f));
  }
  EXPECT_EQ(rec.submits(), 3 * submits);
  EXPECT_THROW(ops::fill(rec, a, 0), Error);
  Recorder plain(dev);
  ops::fill(plain, a, 0);
  plain.run();
  EXPECT_THROW(plain.replay(), Error);
}

TEST_F(Runtime, ProfilerTraceHasOneEventPerDispatch) {
  if (!dev.info().timestamps) GTEST_SKIP() << "no timestamps on this queue";
  bool prof = dev.profiling();
  dev.set_profiling(true);
  dev.profiler().clear();
  Tensor a = make_tensor(dev, {5000}, "a"), s = make_tensor(dev, {1}, "s");
  Recorder rec(dev);
  ops::fill(rec, a, 1);
  ops::reduce(rec, a, s, ops::ReduceOp::Sum);  // two dispatches
  rec.run();
  dev.set_profiling(prof);
  auto j = nlohmann::json::parse(dev.profiler().chrome_trace_json());
  ASSERT_EQ(j["traceEvents"].size(), rec.dispatches());
  EXPECT_EQ(rec.dispatches(), 3u);
  for (auto& e : j["traceEvents"]) {
    EXPECT_EQ(e["ph"], "X");
    EXPECT_GE(e["dur"].get<double>(), 0.0);
  }
  std::string table = dev.profiler().table();
  EXPECT_NE(table.find("reduce"), std::string::npos) << table;
  EXPECT_EQ(s.download()[0], 5000.0f);
  dev.profiler().clear();
}

// Bracket mode times every dispatch but keeps the step's barriers (serial mode adds one before
// every dispatch); its events follow each other without overlap, and the trace and the table
// list every kernel.
TEST_F(Runtime, BracketProfilingKeepsTheBarriersAndListsTheKernels) {
  if (!dev.info().timestamps) GTEST_SKIP() << "no timestamps on this queue";
  const bool prof = dev.profiling();
  const ProfileMode mode = dev.profile_mode();
  Tensor a = make_tensor(dev, {5000}, "a"), b = make_tensor(dev, {5000}, "b"), c = make_tensor(dev, {5000}, "c");
  Tensor s = make_tensor(dev, {1}, "s");
  auto record = [&](ProfileMode m) {
    dev.set_profile_mode(m);
    dev.set_profiling(true);
    dev.profiler().clear();
    Recorder rec(dev);
    ops::fill(rec, a, 1);
    ops::fill(rec, b, 2);
    ops::axpby(rec, 1, a, 1, b, c);          // one barrier: reads a and b
    ops::reduce(rec, c, s, ops::ReduceOp::Sum);  // one more (two dispatches: one more within)
    rec.run();
    dev.set_profiling(prof);
    dev.set_profile_mode(mode);
    return std::make_pair(rec.barriers(), rec.dispatches());
  };
  const auto serial = record(ProfileMode::Serial);
  const auto bracket = record(ProfileMode::Bracket);
  EXPECT_EQ(serial.first, serial.second - 1);
  EXPECT_EQ(bracket.first, 3u);
  EXPECT_EQ(s.download()[0], 15000.0f);
  const auto& ev = dev.profiler().events();
  ASSERT_EQ(ev.size(), bracket.second);
  for (size_t i = 1; i < ev.size(); ++i) {
    EXPECT_GE(ev[i].dur_us, 0.0);
    EXPECT_GE(ev[i].start_us + 1e-6, ev[i - 1].start_us + ev[i - 1].dur_us) << "event " << i << " overlaps";
  }
  auto j = nlohmann::json::parse(dev.profiler().chrome_trace_json());
  std::set<std::string> names;
  for (auto& e : j["traceEvents"]) names.insert(e["name"].get<std::string>());
  EXPECT_EQ(names, (std::set<std::string>{"fill", "eltwise", "reduce"}));
  const std::string table = dev.profiler().table();
  for (const auto& n : names) EXPECT_NE(table.find(n), std::string::npos) << table;
  dev.profiler().clear();
}

TEST_F(Runtime, KernelChoiceAndSubgroupArithmetic) {
  EXPECT_TRUE(dev.info().subgroup_arithmetic);  // every reduction needs it; the device refuses without
  EXPECT_EQ(parse_kernel_choice("gpu", "VKDBA_KERNELS"), KernelChoice::Gpu);
  EXPECT_EQ(parse_kernel_choice("", "VKDBA_KERNELS"), KernelChoice::Auto);
  try {
    parse_kernel_choice("fast", "VKDBA_KERNELS");
    ADD_FAILURE() << "'fast' was accepted";
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "VKDBA_KERNELS takes auto, gpu or cpu, not 'fast'");
  }
  const KernelChoice k = dev.info().kernels;
  dev.set_kernel_choice(KernelChoice::Gpu);
  EXPECT_TRUE(dev.info().gpu_kernels());
  dev.set_kernel_choice(KernelChoice::Cpu);
  EXPECT_FALSE(dev.info().gpu_kernels());
  dev.set_kernel_choice(KernelChoice::Auto);
  EXPECT_EQ(dev.info().gpu_kernels(), !dev.info().is_cpu);
  dev.set_kernel_choice(k);
}

TEST_F(Runtime, ArenaReusesMemory) {
  Arena arena(dev, 1 << 16);
  Tensor a = arena.alloc({1000}, "a"), b = arena.alloc({1000}, "b");
  EXPECT_EQ(a.buf, b.buf);
  EXPECT_GE(b.offset, a.offset + a.bytes());
  EXPECT_EQ(b.offset % 256, 0u);
  Tensor big = arena.alloc({100000}, "big");  // does not fit: a new block
  EXPECT_NE(big.buf, a.buf);
  uint64_t peak = arena.peak();
  arena.reset();
  Tensor c = arena.alloc({1000}, "c");
  EXPECT_EQ(c.buf, a.buf);
  EXPECT_EQ(c.offset, a.offset);
  EXPECT_GE(peak, 3 * 4000u);
}

TEST_F(Runtime, ViewsAndUploadErrors) {
  Tensor t = make_tensor(dev, {4, 5}, "t");
  EXPECT_THROW(t.view(18, {3}), Error);
  EXPECT_THROW(t.reshape({3, 7}), Error);
  std::vector<float> wrong(7);
  EXPECT_THROW(t.upload(wrong), Error);
  std::vector<float> v(20);
  for (int i = 0; i < 20; ++i) v[i] = static_cast<float>(i);
  t.upload(v);
  auto row = t.view(8, {4}).download();  // byte offset 32
  EXPECT_EQ(row[0], 8.0f);
}

TEST(DeviceSelection, UnknownNameIsAClearError) {
  DeviceOptions o;
  o.select = "no-such-gpu-xyz";
  o.log = false;
  try {
    Device d(o);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no-such-gpu-xyz"), std::string::npos);
  }
  o.select = "99";
  EXPECT_THROW(Device d(o), Error);
}

TEST(Safetensors, RoundTripAndErrors) {
  auto dir = std::filesystem::temp_directory_path() / ("vkdba_st_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::string path = (dir / "a.safetensors").string();
  TensorFile f;
  f.tensors["x"] = {{2, 3}, {1, 2, 3, 4, 5, 6}};
  f.tensors["y.bias"] = {{1}, {-0.5f}};
  f.metadata["iterations"] = "6";
  write_safetensors(path, f);
  TensorFile g = read_safetensors(path);
  EXPECT_EQ(g.get("x", {2, 3}).data, f.tensors["x"].data);
  EXPECT_EQ(g.metadata["iterations"], "6");
  EXPECT_THROW(g.get("x", {3, 2}), Error);
  EXPECT_THROW(g.get("nope"), Error);
  {  // truncated file
    std::ifstream in(path, std::ios::binary);
    std::string all((std::istreambuf_iterator<char>(in)), {});
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(all.data(), static_cast<std::streamsize>(all.size() - 5));
  }
  try {
    read_safetensors(path);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos);
  }
  EXPECT_THROW(read_safetensors((dir / "missing.safetensors").string()), Error);
  std::filesystem::remove_all(dir);
}
