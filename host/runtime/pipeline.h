#pragma once
// Compute pipelines, cached by (shader, specialization constants). The descriptor layout is
// read from the SPIR-V itself, so a dispatch that passes the wrong number or kind of bindings is
// refused before it reaches the driver.
//
// The cache persists across processes (pipeline_disk.h): the driver's VkPipelineCache data, and
// the list of pipelines this program created last time, which a new process builds up front on a
// thread pool while it sets up, so its first step finds them ready.
#include <vulkan/vulkan.h>

#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "host/runtime/pipeline_disk.h"

namespace vkdba {

class Device;

enum class BindingKind { StorageBuffer, UniformTexel, StorageTexel, UniformBuffer };
const char* binding_kind_name(BindingKind k);

struct ShaderInterface {
  std::vector<BindingKind> bindings;  // by binding number, set 0, dense from 0
  uint32_t local_size[3] = {1, 1, 1};  // literal sizes (spec-constant sizes read 1)
};
ShaderInterface reflect_spirv(const uint32_t* words, size_t count, const std::string& name);

struct Pipeline {
  std::string shader;
  ShaderInterface iface;
  VkDescriptorSetLayout set_layout = VK_NULL_HANDLE;
  VkPipelineLayout layout = VK_NULL_HANDLE;
  VkPipeline pipeline = VK_NULL_HANDLE;
};

struct PipelineCacheStats {
  std::string path;         // the cache file; empty when the disk cache is off
  bool loaded = false;      // a valid file for this device was read
  std::string warning;      // why a file was ignored or could not be written; empty if none
  size_t listed = 0;        // pipelines the file lists for this program
  size_t prebuilt = 0;      // of those, built up front by the pool
  size_t hits = 0;          // get() found a pipeline built up front
  size_t on_demand = 0;     // get() built a pipeline itself
  double prebuild_seconds = 0;  // wall time of the up-front build
  double on_demand_seconds = 0; // time get() spent building pipelines itself
};

class PipelineCache {
 public:
  // setting: a directory for the disk cache, "off", or empty ($VKDBA_PIPELINE_CACHE, then the
  // user's cache folder); see pipeline_cache_file().
  PipelineCache(Device& dev, const std::string& setting = "", bool log = true);
  ~PipelineCache();  // waits for the pool, then saves the cache when it learned something
  PipelineCache(const PipelineCache&) = delete;
  PipelineCache& operator=(const PipelineCache&) = delete;

  // spec[i] is the 32-bit value of constant_id i. Thread-safe; waits for a pipeline the pool is
  // building rather than building it twice.
  Pipeline& get(const std::string& shader, const std::vector<uint32_t>& spec);
  // Builds these pipelines now on `threads` threads (0: one per core), returning when all are
  // ready; a key whose shader is not in the registry is skipped.
  void prebuild(const std::vector<PipelineKey>& keys, unsigned threads = 0);
  // Waits until the up-front build started by the constructor has finished.
  void wait_prebuilt();
  // Writes the disk cache now (also done on destruction). False, with stats().warning, if not.
  bool save();
  size_t size() const;
  PipelineCacheStats stats() const;

 private:
  enum class State { New, Queued, Building, Ready };
  struct Entry {
    std::unique_ptr<Pipeline> p;
    State state = State::New;
    bool prebuilt = false, hit = false, used = false;
  };
  std::unique_ptr<Pipeline> build(const PipelineKey& key) const;
  void start_pool(const std::vector<PipelineKey>& keys, unsigned threads);
  void worker();
  void stop_pool();

  Device& dev_;
  VkPipelineCache vk_cache_ = VK_NULL_HANDLE;
  CacheIdentity identity_;
  std::string program_;
  bool log_ = true;
  std::vector<uint8_t> loaded_blob_;
  std::vector<ListedPipeline> listed_;   // this program's list as read from the file
  std::vector<ListedPipeline> written_;  // ... as last read or written

  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::map<PipelineKey, Entry> cache_;
  std::vector<PipelineKey> used_;  // keys asked for in this process, in first-use order
  std::vector<PipelineKey> queue_;
  size_t next_ = 0, active_workers_ = 0;
  bool stop_ = false;
  std::vector<std::thread> workers_;
  double pool_start_ = 0;
  PipelineCacheStats stats_;
};

// Push-constant block size every pipeline layout declares (the Vulkan minimum limit).
constexpr uint32_t kPushBytes = 128;

}  // namespace vkdba
