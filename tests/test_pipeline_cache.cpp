// The pipeline cache on disk: a second process (here, a second Device) loads what the first
// saved and builds its pipelines up front; corrupt, truncated and foreign files are ignored with
// a warning naming the file; "off" writes nothing; concurrent get() builds a pipeline once.
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <thread>

#include "host/runtime/pipeline_disk.h"
#include "kernels/basic.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

namespace {

std::unique_ptr<Device> open_device(const std::string& cache) {
  DeviceOptions o;
  o.log = false;
  o.pipeline_cache = cache;
  return std::make_unique<Device>(o);
}

// Some work that needs a few distinct pipelines (fill, eltwise, reduce).
void use_pipelines(Device& d) {
  Tensor a = make_tensor(d, {64}, "a"), b = make_tensor(d, {64}, "b"), s = make_tensor(d, {1}, "s");
  Recorder rec(d);
  ops::fill(rec, a, 2);
  ops::fill(rec, b, 3);
  ops::axpby(rec, 1, a, 1, b, b);
  ops::reduce(rec, b, s, ops::ReduceOp::Sum);
  rec.run();
  ASSERT_EQ(s.download()[0], 64 * 5.0f);
}

std::string cache_path(const Device& d, const std::string& dir) {
  CacheIdentity id;
  id.vendor_id = d.info().vendor_id;
  id.device_id = d.info().device_id;
  id.driver_version = d.info().driver_version;
  std::memcpy(id.uuid, d.info().pipeline_cache_uuid, 16);
  return pipeline_cache_file(id, dir);
}

std::vector<char> read_all(const std::string& p) {
  std::ifstream f(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}
void write_all(const std::string& p, const std::vector<char>& b) {
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f.write(b.data(), static_cast<std::streamsize>(b.size()));
}

}  // namespace

class PipelineDiskCache : public VkTest {};

TEST_F(PipelineDiskCache, SecondDeviceLoadsAndPrebuilds) {
  TempDir dir("pcache_rt");
  std::string path;
  {
    auto d = open_device(dir.path.string());
    path = d->pipelines().stats().path;
    EXPECT_EQ(path, cache_path(*d, dir.path.string()));
    EXPECT_FALSE(d->pipelines().stats().loaded);
    use_pipelines(*d);
    EXPECT_GE(d->pipelines().stats().on_demand, 3u);
  }
  ASSERT_TRUE(std::filesystem::exists(path)) << path;
  auto d = open_device(dir.path.string());
  d->pipelines().wait_prebuilt();
  PipelineCacheStats s = d->pipelines().stats();
  EXPECT_TRUE(s.loaded);
  EXPECT_EQ(s.warning, "");
  EXPECT_GE(s.listed, 3u);
  EXPECT_EQ(s.prebuilt, s.listed);
  use_pipelines(*d);
  s = d->pipelines().stats();
  EXPECT_EQ(s.on_demand, 0u) << "every pipeline of the repeated work should have been built up front";
  EXPECT_EQ(s.hits, s.listed);
  // Nothing new was learned: the file is left as it is.
  auto before = std::filesystem::last_write_time(path);
  EXPECT_TRUE(d->pipelines().save());
  EXPECT_EQ(std::filesystem::last_write_time(path), before);
  // No temporary files are left behind.
  size_t files = 0;
  for (auto& e : std::filesystem::directory_iterator(dir.path)) files += e.is_regular_file();
  EXPECT_EQ(files, 1u);
}

TEST_F(PipelineDiskCache, CorruptFileIsIgnoredWithAWarningAndReplaced) {
  TempDir dir("pcache_bad");
  std::string path;
  {
    auto d = open_device(dir.path.string());
    use_pipelines(*d);
    path = d->pipelines().stats().path;
  }
  const std::vector<char> good = read_all(path);
  ASSERT_GT(good.size(), 64u);
  std::vector<char> flipped = good;
  flipped[good.size() - 3] ^= 0x5a;  // a byte of the pipeline list
  std::vector<char> truncated(good.begin(), good.begin() + static_cast<long>(good.size() / 2));
  const std::vector<char> garbage(300, 'x');
  for (const auto& [bytes, why] : {std::pair{flipped, "checksum"}, std::pair{truncated, "truncated"},
                                   std::pair{garbage, "not a vkdba pipeline cache"}}) {
    write_all(path, bytes);
    auto d = open_device(dir.path.string());
    PipelineCacheStats s = d->pipelines().stats();
    EXPECT_FALSE(s.loaded) << why;
    EXPECT_EQ(s.listed, 0u) << why;
    EXPECT_NE(s.warning.find(path), std::string::npos) << s.warning;
    EXPECT_NE(s.warning.find(why), std::string::npos) << s.warning;
    EXPECT_EQ(s.warning.find('\n'), std::string::npos) << "one line: " << s.warning;
    use_pipelines(*d);  // still works, building on demand
  }
  // The last device rewrote a valid file over the garbage.
  auto d = open_device(dir.path.string());
  EXPECT_TRUE(d->pipelines().stats().loaded);
  EXPECT_EQ(d->pipelines().stats().warning, "");
}

TEST_F(PipelineDiskCache, FileOfAnotherDeviceIsIgnored) {
  TempDir dir("pcache_foreign");
  std::string path;
  {
    auto d = open_device(dir.path.string());
    use_pipelines(*d);
    path = d->pipelines().stats().path;
  }
  // The header: magic (8), format (4), vendor, device, driver version (12), then the UUID.
  for (size_t at : {size_t{8 + 4 + 12 + 5}, size_t{8 + 4}, size_t{8 + 4 + 8}}) {
    std::vector<char> b = read_all(path);
    b[at] ^= 0x01;
    write_all(path, b);
    auto d = open_device(dir.path.string());
    PipelineCacheStats s = d->pipelines().stats();
    EXPECT_FALSE(s.loaded) << "byte " << at;
    EXPECT_NE(s.warning.find(path), std::string::npos) << s.warning;
    EXPECT_TRUE(s.warning.find("another device") != std::string::npos ||
                s.warning.find("another driver") != std::string::npos) << s.warning;
    b[at] ^= 0x01;
    write_all(path, b);
  }
}

TEST_F(PipelineDiskCache, EnvironmentChoosesTheFolderOrOff) {
  TempDir dir("pcache_env");
  const char* old_env = std::getenv("VKDBA_PIPELINE_CACHE");
  const std::string saved = old_env ? old_env : "";
  const char* old_xdg = std::getenv("XDG_CACHE_HOME");
  const std::string saved_xdg = old_xdg ? old_xdg : "";
  ::setenv("XDG_CACHE_HOME", dir.path.c_str(), 1);
  ::setenv("VKDBA_PIPELINE_CACHE", "off", 1);
  {
    auto d = open_device("");
    EXPECT_EQ(d->pipelines().stats().path, "");
    use_pipelines(*d);
    EXPECT_TRUE(d->pipelines().save());
  }
  EXPECT_FALSE(std::filesystem::exists(dir.path / "vkdba"));  // (the driver may cache its own files there)
  ::unsetenv("VKDBA_PIPELINE_CACHE");
  {
    auto d = open_device("");
    EXPECT_EQ(d->pipelines().stats().path.rfind((dir.path / "vkdba").string() + "/", 0), 0u)
        << d->pipelines().stats().path;
    use_pipelines(*d);
  }
  EXPECT_FALSE(std::filesystem::is_empty(dir.path / "vkdba"));
  ::setenv("VKDBA_PIPELINE_CACHE", (dir.path / "elsewhere").c_str(), 1);
  {
    auto d = open_device("");
    EXPECT_EQ(d->pipelines().stats().path.rfind((dir.path / "elsewhere").string() + "/", 0), 0u);
  }
  if (old_env) ::setenv("VKDBA_PIPELINE_CACHE", saved.c_str(), 1);
  else ::unsetenv("VKDBA_PIPELINE_CACHE");
  if (old_xdg) ::setenv("XDG_CACHE_HOME", saved_xdg.c_str(), 1);
  else ::unsetenv("XDG_CACHE_HOME");
}

TEST_F(PipelineDiskCache, ConcurrentGetBuildsOnce) {
  auto d = open_device("off");
  std::vector<Pipeline*> got(8, nullptr);
  std::vector<std::thread> ts;
  for (size_t i = 0; i < got.size(); ++i)
    ts.emplace_back([&, i] { got[i] = &d->pipelines().get("fill", {}); });
  for (auto& t : ts) t.join();
  for (Pipeline* p : got) EXPECT_EQ(p, got[0]);
  EXPECT_EQ(d->pipelines().stats().on_demand, 1u);
  // prebuild() of listed keys: unknown shaders are skipped, known ones are built.
  d->pipelines().prebuild({{"eltwise", {0}}, {"no_such_shader", {}}}, 2);
  EXPECT_EQ(d->pipelines().stats().prebuilt, 1u);
  EXPECT_EQ(d->pipelines().size(), 2u);
}

TEST_F(PipelineDiskCache, PipelinesUnusedForSeveralRunsLeaveTheList) {
  TempDir dir("pcache_idle");
  size_t all = 0;
  {
    auto d = open_device(dir.path.string());
    use_pipelines(*d);
    all = d->pipelines().stats().on_demand;
  }
  ASSERT_GE(all, 3u);
  // Runs that use only fill: the other pipelines stay listed (and built up front) through
  // kMaxIdleRuns runs without use, then leave.
  for (uint32_t run = 0; run <= kMaxIdleRuns; ++run) {
    auto d = open_device(dir.path.string());
    EXPECT_EQ(d->pipelines().stats().listed, all) << "run " << run;
    Tensor a = make_tensor(*d, {16}, "a");
    Recorder rec(*d);
    ops::fill(rec, a, 1);
    rec.run();
  }
  auto d = open_device(dir.path.string());
  EXPECT_EQ(d->pipelines().stats().listed, 1u);
}
