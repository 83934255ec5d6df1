#include "host/runtime/pipeline.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <set>
#include <unordered_map>

#include "host/runtime/device.h"
#include "host/runtime/shader_registry.h"
#include "host/runtime/vk_check.h"

namespace vkdba {

const std::span<const ShaderEntry> shader_registry();

const ShaderEntry& find_shader(std::string_view name) {
  for (const ShaderEntry& e : shader_registry())
    if (name == e.name) return e;
  fail("shader '", std::string(name), "' is not in the registry (is shaders/", std::string(name),
       ".comp or a //! variant of it built?)");
}

const char* binding_kind_name(BindingKind k) {
  switch (k) {
    case BindingKind::StorageBuffer: return "storage buffer";
    case BindingKind::UniformTexel: return "uniform texel buffer";
    case BindingKind::StorageTexel: return "storage texel buffer";
    case BindingKind::UniformBuffer: return "uniform buffer";
  }
  return "?";
}

// Just enough SPIR-V parsing to find set-0 bindings and what kind each is.
ShaderInterface reflect_spirv(const uint32_t* w, size_t n, const std::string& name) {
  if (n < 5 || w[0] != 0x07230203u) fail("shader '", name, "' is not SPIR-V");
  enum { OpTypeImage = 25, OpTypeSampledImage = 27, OpTypeStruct = 30, OpTypePointer = 32, OpVariable = 59,
         OpDecorate = 71, OpExecutionMode = 16 };
  std::unordered_map<uint32_t, uint32_t> binding, set, ptr_type, ptr_class, var_type, sampled_of;
  std::unordered_map<uint32_t, std::pair<uint32_t, uint32_t>> image;  // id -> (dim, sampled)
  std::unordered_map<uint32_t, bool> buffer_block, is_struct;
  ShaderInterface out;
  for (size_t i = 5; i < n;) {
    uint32_t op = w[i] & 0xffff, wc = w[i] >> 16;
    if (wc == 0 || i + wc > n) fail("shader '", name, "': malformed SPIR-V");
    const uint32_t* a = w + i + 1;
    switch (op) {
      case OpDecorate:
        if (a[1] == 33) binding[a[0]] = a[2];
        else if (a[1] == 34) set[a[0]] = a[2];
        else if (a[1] == 3) buffer_block[a[0]] = true;
        break;
      case OpTypePointer: ptr_class[a[0]] = a[1]; ptr_type[a[0]] = a[2]; break;
      case OpVariable: var_type[a[1]] = a[0]; break;
      case OpTypeImage: image[a[0]] = {a[2], a[6]}; break;
      case OpTypeSampledImage: sampled_of[a[0]] = a[1]; break;
      case OpTypeStruct: is_struct[a[0]] = true; break;
      case OpExecutionMode:
        if (a[1] == 17 && wc >= 6) { out.local_size[0] = a[2]; out.local_size[1] = a[3]; out.local_size[2] = a[4]; }
        break;
      default: break;
    }
    i += wc;
  }
  std::map<uint32_t, BindingKind> kinds;
  for (auto& [var, b] : binding) {
    if (set.count(var) && set[var] != 0) fail("shader '", name, "' uses descriptor set ", set[var], "; only set 0 is supported");
    uint32_t pt = var_type.at(var), cls = ptr_class.at(pt), ty = ptr_type.at(pt);
    BindingKind k;
    if (cls == 12) k = BindingKind::StorageBuffer;
    else if (cls == 2) k = buffer_block.count(ty) ? BindingKind::StorageBuffer : BindingKind::UniformBuffer;
    else if (cls == 0) {
      uint32_t img = sampled_of.count(ty) ? sampled_of[ty] : ty;
      if (!image.count(img) || image[img].first != 5) fail("shader '", name, "' binding ", b, ": only buffer descriptors are supported");
      k = image[img].second == 2 ? BindingKind::StorageTexel : BindingKind::UniformTexel;
    } else fail("shader '", name, "' binding ", b, " has an unsupported storage class ", cls);
    kinds[b] = k;
  }
  for (auto& [b, k] : kinds) {
    if (b != out.bindings.size()) fail("shader '", name, "' bindings must be numbered densely from 0 (gap before ", b, ")");
    out.bindings.push_back(k);
  }
  return out;
}

static VkDescriptorType vk_type(BindingKind k) {
  switch (k) {
    case BindingKind::StorageBuffer: return VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
    case BindingKind::UniformTexel: return VK_DESCRIPTOR_TYPE_UNIFORM_TEXEL_BUFFER;
    case BindingKind::StorageTexel: return VK_DESCRIPTOR_TYPE_STORAGE_TEXEL_BUFFER;
    case BindingKind::UniformBuffer: return VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER;
  }
  return VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
}

static double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

PipelineCache::PipelineCache(Device& dev, const std::string& setting, bool log) : dev_(dev), log_(log) {
  const DeviceInfo& di = dev_.info();
  identity_.vendor_id = di.vendor_id;
  identity_.device_id = di.device_id;
  identity_.driver_version = di.driver_version;
  std::memcpy(identity_.uuid, di.pipeline_cache_uuid, 16);
  program_ = program_name();
  stats_.path = pipeline_cache_file(identity_, setting);
  if (!stats_.path.empty()) {
    if (auto c = read_pipeline_cache(stats_.path, identity_, stats_.warning)) {
      stats_.loaded = true;
      loaded_blob_ = std::move(c->driver_blob);
      if (auto it = c->programs.find(program_); it != c->programs.end()) listed_ = written_ = std::move(it->second);
    } else if (!stats_.warning.empty()) {
      std::fprintf(stderr, "%s\n", stats_.warning.c_str());
    }
  }
  VkPipelineCacheCreateInfo ci{VK_STRUCTURE_TYPE_PIPELINE_CACHE_CREATE_INFO};
  ci.initialDataSize = loaded_blob_.size();
  ci.pInitialData = loaded_blob_.empty() ? nullptr : loaded_blob_.data();
  // Drivers check the blob's own header and ignore data that is not theirs; should one refuse
  // it outright, start empty rather than fail.
  if (vkCreatePipelineCache(dev_.handle(), &ci, nullptr, &vk_cache_) != VK_SUCCESS) {
    ci.initialDataSize = 0;
    ci.pInitialData = nullptr;
    VK_CHECK(vkCreatePipelineCache(dev_.handle(), &ci, nullptr, &vk_cache_));
  }
  stats_.listed = listed_.size();
  std::vector<PipelineKey> keys;
  for (const ListedPipeline& l : listed_) keys.push_back(l.key);
  if (!keys.empty()) start_pool(keys, 0);
}

PipelineCache::~PipelineCache() {
  stop_pool();
  try {
    save();
  } catch (const std::exception& e) {  // the cache is an optimisation: never fail the exit
    if (log_) std::fprintf(stderr, "vkdba: the pipeline cache was not saved: %s\n", e.what());
  }
  for (auto& [k, e] : cache_) {
    if (!e.p) continue;
    vkDestroyPipeline(dev_.handle(), e.p->pipeline, nullptr);
    vkDestroyPipelineLayout(dev_.handle(), e.p->layout, nullptr);
    vkDestroyDescriptorSetLayout(dev_.handle(), e.p->set_layout, nullptr);
  }
  vkDestroyPipelineCache(dev_.handle(), vk_cache_, nullptr);
}

std::unique_ptr<Pipeline> PipelineCache::build(const PipelineKey& key) const {
  const auto& [shader, spec] = key;
  const ShaderEntry& e = find_shader(shader);
  auto p = std::make_unique<Pipeline>();
  p->shader = shader;
  p->iface = reflect_spirv(e.words, e.count, shader);
  VkDevice d = dev_.handle();

  std::vector<VkDescriptorSetLayoutBinding> lb;
  for (uint32_t b = 0; b < p->iface.bindings.size(); ++b)
    lb.push_back({b, vk_type(p->iface.bindings[b]), 1, VK_SHADER_STAGE_COMPUTE_BIT, nullptr});
  VkDescriptorSetLayoutCreateInfo dl{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO};
  dl.flags = VK_DESCRIPTOR_SET_LAYOUT_CREATE_PUSH_DESCRIPTOR_BIT_KHR;
  dl.bindingCount = static_cast<uint32_t>(lb.size());
  dl.pBindings = lb.data();
  VK_CHECK(vkCreateDescriptorSetLayout(d, &dl, nullptr, &p->set_layout));
  VkPushConstantRange pr{VK_SHADER_STAGE_COMPUTE_BIT, 0, kPushBytes};
  VkPipelineLayoutCreateInfo pl{VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO};
  pl.setLayoutCount = 1;
  pl.pSetLayouts = &p->set_layout;
  pl.pushConstantRangeCount = 1;
  pl.pPushConstantRanges = &pr;
  VkResult r = vkCreatePipelineLayout(d, &pl, nullptr, &p->layout);
  VkShaderModule mod = VK_NULL_HANDLE;
  if (r == VK_SUCCESS) {
    VkShaderModuleCreateInfo sm{VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO};
    sm.codeSize = e.count * 4;
    sm.pCode = e.words;
    r = vkCreateShaderModule(d, &sm, nullptr, &mod);
  }
  if (r == VK_SUCCESS) {
    std::vector<VkSpecializationMapEntry> me;
    for (uint32_t i = 0; i < spec.size(); ++i) me.push_back({i, i * 4, 4});
    VkSpecializationInfo si{static_cast<uint32_t>(me.size()), me.data(), spec.size() * 4, spec.data()};
    VkComputePipelineCreateInfo cp{VK_STRUCTURE_TYPE_COMPUTE_PIPELINE_CREATE_INFO};
    cp.stage = {VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO};
    cp.stage.stage = VK_SHADER_STAGE_COMPUTE_BIT;
    cp.stage.module = mod;
    cp.stage.pName = "main";
    cp.stage.pSpecializationInfo = spec.empty() ? nullptr : &si;
    cp.layout = p->layout;
    r = vkCreateComputePipelines(d, vk_cache_, 1, &cp, nullptr, &p->pipeline);
    vkDestroyShaderModule(d, mod, nullptr);
  }
  if (r != VK_SUCCESS) {
    vkDestroyPipelineLayout(d, p->layout, nullptr);
    vkDestroyDescriptorSetLayout(d, p->set_layout, nullptr);
    fail("creating the pipeline for shader '", shader, "' failed: ", vk_result_name(r));
  }
  return p;
}

Pipeline& PipelineCache::get(const std::string& shader, const std::vector<uint32_t>& spec) {
  std::unique_lock<std::mutex> lock(mutex_);
  PipelineKey key(shader, spec);
  Entry& e = cache_[key];  // map nodes stay put
  if (!e.used) {
    e.used = true;
    used_.push_back(key);
    if (used_.size() == 1 && log_ && !stats_.path.empty() && listed_.empty())
      std::fprintf(stderr, "vkdba: no pipelines listed for %s in %s yet: building them as they are first used\n",
                   program_.c_str(), stats_.path.c_str());
  }
  for (;;) {
    if (e.state == State::Ready) {
      if (e.prebuilt && !e.hit) {
        e.hit = true;
        ++stats_.hits;
      }
      return *e.p;
    }
    if (e.state != State::Building) break;
    cv_.wait(lock);
  }
  // New, or listed but not started: build it here rather than wait behind the pool's queue.
  e.state = State::Building;
  lock.unlock();
  const double t0 = now_s();
  std::unique_ptr<Pipeline> p;
  try {
    p = build(key);
  } catch (...) {
    lock.lock();
    e.state = State::New;
    cv_.notify_all();
    throw;
  }
  lock.lock();
  stats_.on_demand_seconds += now_s() - t0;
  ++stats_.on_demand;
  e.p = std::move(p);
  e.state = State::Ready;
  cv_.notify_all();
  return *e.p;
}

void PipelineCache::start_pool(const std::vector<PipelineKey>& keys, unsigned threads) {
  std::lock_guard<std::mutex> lock(mutex_);
  std::set<std::string> known;
  for (const ShaderEntry& s : shader_registry()) known.insert(s.name);
  for (const PipelineKey& k : keys) {
    if (!known.count(k.first)) continue;  // a shader of an older build
    Entry& e = cache_[k];
    if (e.state != State::New) continue;
    e.state = State::Queued;
    queue_.push_back(k);
  }
  if (queue_.size() == next_) return;
  // lavapipe (Mesa 22.3) creates one pipeline at a time whatever the threads (152 pipelines:
  // 3.5 s on 1 thread or 2), so one builder there leaves the other core to the program's setup.
  if (threads == 0) threads = dev_.info().is_cpu ? 1u : std::max(1u, std::thread::hardware_concurrency());
  threads = std::min<unsigned>(threads, static_cast<unsigned>(queue_.size() - next_));
  pool_start_ = now_s();
  if (log_)
    std::fprintf(stderr, "vkdba: building %zu pipelines on %u thread(s) (listed in %s)\n", queue_.size() - next_, threads,
                 stats_.path.empty() ? "the request" : stats_.path.c_str());
  stop_ = false;
  for (unsigned i = 0; i < threads; ++i) {
    ++active_workers_;
    workers_.emplace_back([this] { worker(); });
  }
}

void PipelineCache::worker() {
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    while (next_ < queue_.size() && cache_.at(queue_[next_]).state != State::Queued) ++next_;
    if (stop_ || next_ >= queue_.size()) break;
    const PipelineKey key = queue_[next_++];
    Entry& e = cache_.at(key);
    e.state = State::Building;
    lock.unlock();
    std::unique_ptr<Pipeline> p;
    try {
      p = build(key);
    } catch (const std::exception&) {
      // get() builds it again and reports the error where the pipeline is needed.
    }
    lock.lock();
    if (p) {
      e.p = std::move(p);
      e.state = State::Ready;
      e.prebuilt = true;
      ++stats_.prebuilt;
    } else {
      e.state = State::New;
    }
    cv_.notify_all();
  }
  if (--active_workers_ == 0) {
    stats_.prebuild_seconds = now_s() - pool_start_;
    if (log_ && !stop_)
      std::fprintf(stderr, "vkdba: %zu pipelines built up front in %.1f s\n", stats_.prebuilt, stats_.prebuild_seconds);
    cv_.notify_all();
  }
}

void PipelineCache::prebuild(const std::vector<PipelineKey>& keys, unsigned threads) {
  start_pool(keys, threads);
  wait_prebuilt();
}

void PipelineCache::wait_prebuilt() {
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait(lock, [&] { return active_workers_ == 0; });
  lock.unlock();
  for (auto& w : workers_) w.join();
  workers_.clear();
}

void PipelineCache::stop_pool() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wait_prebuilt();
}

bool PipelineCache::save() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (stats_.path.empty()) return true;
  // This program's list: what it used, in first-use order (built first next time), then what it
  // listed and did not use this time, for kMaxIdleRuns runs (another mode of the same program
  // may need it again).
  std::vector<ListedPipeline> list;
  for (const PipelineKey& k : used_) list.push_back({k, 0});
  for (const ListedPipeline& l : listed_) {
    auto it = cache_.find(l.key);
    if ((it == cache_.end() || !it->second.used) && l.idle < kMaxIdleRuns) list.push_back({l.key, l.idle + 1});
  }
  size_t n = 0;
  VK_CHECK(vkGetPipelineCacheData(dev_.handle(), vk_cache_, &n, nullptr));
  std::vector<uint8_t> blob(n);
  VK_CHECK(vkGetPipelineCacheData(dev_.handle(), vk_cache_, &n, blob.data()));
  blob.resize(n);
  if (stats_.loaded && list == written_ && blob == loaded_blob_) return true;
  if (list.empty() && !stats_.loaded) return true;  // nothing to remember
  // Another process may have saved since this one loaded: keep its other programs' lists.
  std::string w;
  CacheContents c;
  if (auto cur = read_pipeline_cache(stats_.path, identity_, w)) c = std::move(*cur);
  c.driver_blob = std::move(blob);
  c.programs[program_] = std::move(list);
  if (!write_pipeline_cache(stats_.path, identity_, c, w)) {
    stats_.warning = w;
    if (log_) std::fprintf(stderr, "%s\n", w.c_str());
    return false;
  }
  loaded_blob_ = c.driver_blob;
  written_ = c.programs[program_];
  stats_.loaded = true;
  return true;
}

size_t PipelineCache::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  size_t n = 0;
  for (auto& [k, e] : cache_) n += e.state == State::Ready;
  return n;
}

PipelineCacheStats PipelineCache::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return stats_;
}

}  // namespace vkdba
