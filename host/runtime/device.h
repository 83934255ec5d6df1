#pragma once
// The Vulkan device: instance, physical-device choice, one compute queue, memory types, the
// pipeline cache and the profiler. One Device per process is the normal use.
#include <vulkan/vulkan.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace vkdba {

class PipelineCache;
class Profiler;

// How profiling times dispatches. Serial: a barrier before every dispatch, so each timestamp
// pair measures that dispatch alone (the step runs slower: nothing overlaps). Bracket:
// timestamps only, the step's barriers as without profiling; a dispatch's time is then how far
// it moved the queue's completion forward (from the later of its start and the previous
// dispatch's end to its end), so the times add up to the step's device time.
enum class ProfileMode { Serial, Bracket };

struct DeviceOptions {
  // Device by index or name substring; empty = $VKDBA_DEVICE, else discrete > integrated > CPU.
  std::string select;
  // Without a selection: the nth device of the preferred type (modulo their count), so that the
  // ranks of one machine take one device each.
  int nth = 0;
  // Khronos validation layer (if installed); also on when $VKDBA_VALIDATION=1.
  bool validation = false;
  // Timestamp every dispatch; also on when $VKDBA_PROFILE=1 (or =serial, =bracket: the mode).
  bool profiling = false;
  // $VKDBA_PROFILE_MODE=serial|bracket overrides it (for tools that switch profiling on).
  ProfileMode profile_mode = ProfileMode::Serial;
  bool log = true;  // print the chosen device, driver and subgroup size to stderr
  // Pipeline cache on disk: a directory, "off", or empty for $VKDBA_PIPELINE_CACHE, then
  // $XDG_CACHE_HOME/vkdba or ~/.cache/vkdba (host/runtime/pipeline_disk.h).
  std::string pipeline_cache;
};

// Which kernel variants the ops pick. Auto: by the device's properties (the GPU variants, such
// as shared-memory tiles and subgroup reductions, where the device is not a CPU); Gpu: the GPU
// variants wherever the device can run them (how they are tested on lavapipe); Cpu: the
// variants tuned for a CPU device. $VKDBA_KERNELS=auto|gpu|cpu sets it at start.
enum class KernelChoice { Auto, Gpu, Cpu };
KernelChoice parse_kernel_choice(const std::string& text, const std::string& source);

struct DeviceInfo {
  std::string name, driver, type;
  uint32_t vendor_id = 0, device_id = 0, driver_version = 0, subgroup_size = 0, api_version = 0;
  uint8_t pipeline_cache_uuid[16] = {};
  bool is_cpu = false;
  uint64_t max_storage_range = 0, max_texel_elements = 0, max_alloc = 0;
  uint64_t min_storage_align = 0, min_texel_align = 0;
  uint32_t max_shared_bytes = 0, max_workgroup_invocations = 0, max_push_bytes = 0;
  uint32_t max_groups[3] = {0, 0, 0};
  float timestamp_period_ns = 0;
  bool timestamps = false;
  bool float_atomic_add = false;  // VK_EXT_shader_atomic_float on storage buffers
  bool subgroup_arithmetic = false;  // subgroupAdd and friends in compute shaders
  KernelChoice kernels = KernelChoice::Auto;
  // Whether an op takes its GPU variant (one the device can run: the caller checks that).
  bool gpu_kernels() const { return kernels == KernelChoice::Gpu || (kernels == KernelChoice::Auto && !is_cpu); }
  // A shader family's name with its float-atomic variant where the device has the feature.
  std::string atomic_variant(const std::string& shader, const std::string& suffix = "_fatomic") const {
    return float_atomic_add ? shader + suffix : shader;
  }
  std::string summary() const;
};

class Device {
 public:
  explicit Device(const DeviceOptions& opts = {});
  ~Device();
  Device(const Device&) = delete;
  Device& operator=(const Device&) = delete;

  const DeviceInfo& info() const { return info_; }
  VkDevice handle() const { return dev_; }
  VkPhysicalDevice physical() const { return phys_; }
  VkQueue queue() const { return queue_; }
  uint32_t queue_family() const { return family_; }
  VkCommandPool command_pool() const { return pool_; }
  PipelineCache& pipelines() { return *pipelines_; }
  Profiler& profiler() { return *profiler_; }
  bool profiling() const { return profiling_; }
  void set_profiling(bool on) { profiling_ = on && info_.timestamps; }
  ProfileMode profile_mode() const { return profile_mode_; }
  void set_profile_mode(ProfileMode m) { profile_mode_ = m; }
  bool validation_enabled() const { return validation_; }
  // Lowers the bytes one binding may span (storage range, and texel range at 4 bytes a texel)
  // to `bytes`, or restores the driver's limits with 0, so the split paths of the ops
  // (host/runtime/split.h) run on any device; $VKDBA_MAX_BINDING_BYTES sets it at start.
  void set_binding_limit(uint64_t bytes);
  // Tests: the kernel variants the ops pick from now on (see KernelChoice).
  void set_kernel_choice(KernelChoice k) { info_.kernels = k; }

  // Memory placement: host-visible device memory when the driver has plenty of it (lavapipe,
  // resizable BAR), else device-local memory reached through staging copies.
  bool tensors_host_visible() const { return host_visible_; }
  uint32_t memory_type(uint32_t type_bits, VkMemoryPropertyFlags want) const;
  uint64_t bytes_allocated() const { return allocated_; }
  uint64_t peak_bytes_allocated() const { return peak_; }
  void note_alloc(int64_t delta);

  // Submits one command buffer recorded by fn and waits (uploads, downloads, one-off work).
  void run_now(const std::function<void(VkCommandBuffer)>& fn);
  void wait_idle();

  // Validation-layer messages since the last take (errors and warnings).
  size_t validation_message_count() const;
  std::vector<std::string> take_validation_messages();
  void add_validation_message(std::string m);

  PFN_vkCmdPushDescriptorSetKHR push_descriptor = nullptr;

 private:
  // The constructor's steps, in order.
  void create_instance(const DeviceOptions& opts);
  void pick_physical_device(const DeviceOptions& opts);
  void read_device_info();
  void create_logical_device();
  void choose_memory();

  DeviceInfo info_;
  VkInstance instance_ = VK_NULL_HANDLE;
  VkDebugUtilsMessengerEXT messenger_ = VK_NULL_HANDLE;
  VkPhysicalDevice phys_ = VK_NULL_HANDLE;
  VkDevice dev_ = VK_NULL_HANDLE;
  VkQueue queue_ = VK_NULL_HANDLE;
  uint32_t family_ = 0;
  VkCommandPool pool_ = VK_NULL_HANDLE;
  VkPhysicalDeviceMemoryProperties mem_{};
  bool host_visible_ = true, validation_ = false, profiling_ = false;
  ProfileMode profile_mode_ = ProfileMode::Serial;
  uint64_t driver_storage_range_ = 0, driver_texel_elements_ = 0;
  uint64_t allocated_ = 0, peak_ = 0;
  std::unique_ptr<PipelineCache> pipelines_;
  std::unique_ptr<Profiler> profiler_;
  mutable std::mutex msg_mutex_;
  std::vector<std::string> messages_;
};

}  // namespace vkdba
