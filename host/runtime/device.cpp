#include "host/runtime/device.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <utility>

#include "host/runtime/pipeline.h"
#include "host/runtime/profiler.h"
#include "host/runtime/vk_check.h"

namespace vkdba {

static bool env_on(const char* name) {
  const char* v = std::getenv(name);
  return v && *v && std::strcmp(v, "0") != 0;
}

std::string DeviceInfo::summary() const {
  char buf[512];
  std::snprintf(buf, sizeof buf, "%s (%s), driver %s, Vulkan %u.%u, subgroup %u%s%s", name.c_str(),
                type.c_str(), driver.c_str(), VK_API_VERSION_MAJOR(api_version),
                VK_API_VERSION_MINOR(api_version), subgroup_size, float_atomic_add ? ", float atomics" : "",
                kernels == KernelChoice::Gpu   ? ", GPU kernels forced"
                : kernels == KernelChoice::Cpu ? ", CPU kernels forced"
                                               : "");
  return buf;
}

KernelChoice parse_kernel_choice(const std::string& text, const std::string& source) {
  if (text.empty() || text == "auto") return KernelChoice::Auto;
  if (text == "gpu") return KernelChoice::Gpu;
  if (text == "cpu") return KernelChoice::Cpu;
  fail(source, " takes auto, gpu or cpu, not '", text, "'");
}

static VKAPI_ATTR VkBool32 VKAPI_CALL on_debug_message(VkDebugUtilsMessageSeverityFlagBitsEXT sev,
                                                       VkDebugUtilsMessageTypeFlagsEXT,
                                                       const VkDebugUtilsMessengerCallbackDataEXT* d,
                                                       void* user) {
  if (sev < VK_DEBUG_UTILS_MESSAGE_SEVERITY_WARNING_BIT_EXT) return VK_FALSE;
  std::string m = d && d->pMessage ? d->pMessage : "(no text)";
  std::fprintf(stderr, "[validation] %s\n", m.c_str());
  static_cast<Device*>(user)->add_validation_message(std::move(m));
  return VK_FALSE;
}

static const char* type_name(VkPhysicalDeviceType t) {
  switch (t) {
    case VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU: return "discrete GPU";
    case VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU: return "integrated GPU";
    case VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU: return "virtual GPU";
    case VK_PHYSICAL_DEVICE_TYPE_CPU: return "CPU";
    default: return "other";
  }
}

static int type_rank(VkPhysicalDeviceType t) {
  switch (t) {
    case VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU: return 0;
    case VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU: return 1;
    case VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU: return 2;
    case VK_PHYSICAL_DEVICE_TYPE_CPU: return 3;
    default: return 4;
  }
}

// The instance, with the validation layer when asked for and installed.
void Device::create_instance(const DeviceOptions& opts) {
  uint32_t nl = 0;
  vkEnumerateInstanceLayerProperties(&nl, nullptr);
  std::vector<VkLayerProperties> layers(nl);
  vkEnumerateInstanceLayerProperties(&nl, layers.data());
  const char* vl = "VK_LAYER_KHRONOS_validation";
  bool have_vl = std::any_of(layers.begin(), layers.end(),
                             [&](auto& l) { return std::strcmp(l.layerName, vl) == 0; });
  if (validation_ && !have_vl) {
    if (opts.log) std::fprintf(stderr, "vkdba: validation requested but %s is not installed\n", vl);
    validation_ = false;
  }
  VkApplicationInfo app{VK_STRUCTURE_TYPE_APPLICATION_INFO};
  app.pApplicationName = "vkdba";
  app.apiVersion = VK_API_VERSION_1_2;
  VkInstanceCreateInfo ici{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
  ici.pApplicationInfo = &app;
  std::vector<const char*> iexts;
  if (validation_) {
    ici.enabledLayerCount = 1;
    ici.ppEnabledLayerNames = &vl;
    iexts.push_back(VK_EXT_DEBUG_UTILS_EXTENSION_NAME);
  }
  ici.enabledExtensionCount = static_cast<uint32_t>(iexts.size());
  ici.ppEnabledExtensionNames = iexts.data();
  VkResult r = vkCreateInstance(&ici, nullptr, &instance_);
  if (r == VK_ERROR_INCOMPATIBLE_DRIVER || r == VK_ERROR_INITIALIZATION_FAILED)
    fail("no Vulkan driver found (", vk_result_name(r),
         "): install a GPU driver, or Mesa's lavapipe (apt-get install mesa-vulkan-drivers)");
  VK_CHECK(r);
  if (validation_) {
    auto create = reinterpret_cast<PFN_vkCreateDebugUtilsMessengerEXT>(
        vkGetInstanceProcAddr(instance_, "vkCreateDebugUtilsMessengerEXT"));
    VkDebugUtilsMessengerCreateInfoEXT mci{VK_STRUCTURE_TYPE_DEBUG_UTILS_MESSENGER_CREATE_INFO_EXT};
    mci.messageSeverity = VK_DEBUG_UTILS_MESSAGE_SEVERITY_WARNING_BIT_EXT | VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT;
    mci.messageType = VK_DEBUG_UTILS_MESSAGE_TYPE_GENERAL_BIT_EXT | VK_DEBUG_UTILS_MESSAGE_TYPE_VALIDATION_BIT_EXT |
                      VK_DEBUG_UTILS_MESSAGE_TYPE_PERFORMANCE_BIT_EXT;
    mci.pfnUserCallback = on_debug_message;
    mci.pUserData = this;
    if (create) VK_CHECK(create(instance_, &mci, nullptr, &messenger_));
  }
}

// By $VKDBA_DEVICE / the option (index or name substring), else by type rank.
void Device::pick_physical_device(const DeviceOptions& opts) {
  uint32_t np = 0;
  VK_CHECK(vkEnumeratePhysicalDevices(instance_, &np, nullptr));
  if (np == 0) fail("no Vulkan device found: install a GPU driver or mesa-vulkan-drivers (lavapipe)");
  std::vector<VkPhysicalDevice> phys(np);
  VK_CHECK(vkEnumeratePhysicalDevices(instance_, &np, phys.data()));
  std::vector<VkPhysicalDeviceProperties> props(np);
  for (uint32_t i = 0; i < np; ++i) vkGetPhysicalDeviceProperties(phys[i], &props[i]);
  std::string sel = opts.select;
  if (sel.empty() && std::getenv("VKDBA_DEVICE")) sel = std::getenv("VKDBA_DEVICE");
  int chosen = -1;
  if (!sel.empty()) {
    bool numeric = std::all_of(sel.begin(), sel.end(), [](char c) { return c >= '0' && c <= '9'; });
    if (numeric) {
      int idx = std::atoi(sel.c_str());
      if (idx < 0 || idx >= static_cast<int>(np)) fail("device index ", idx, " out of range: ", np, " devices");
      chosen = idx;
    } else {
      for (uint32_t i = 0; i < np && chosen < 0; ++i)
        if (std::string(props[i].deviceName).find(sel) != std::string::npos) chosen = static_cast<int>(i);
      if (chosen < 0) {
        std::string names;
        for (auto& p : props) names += std::string(names.empty() ? "" : ", ") + p.deviceName;
        fail("no Vulkan device matches '", sel, "'; devices: ", names);
      }
    }
  } else {
    chosen = 0;
    for (uint32_t i = 1; i < np; ++i)
      if (type_rank(props[i].deviceType) < type_rank(props[chosen].deviceType)) chosen = static_cast<int>(i);
    std::vector<int> same;
    for (uint32_t i = 0; i < np; ++i)
      if (type_rank(props[i].deviceType) == type_rank(props[chosen].deviceType)) same.push_back(static_cast<int>(i));
    if (opts.nth > 0) chosen = same[static_cast<size_t>(opts.nth) % same.size()];
  }
  phys_ = phys[chosen];
}

// The chosen device's properties and limits, and a queue family with compute.
void Device::read_device_info() {
  VkPhysicalDeviceDriverProperties drv{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_DRIVER_PROPERTIES};
  VkPhysicalDeviceSubgroupProperties sg{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SUBGROUP_PROPERTIES};
  sg.pNext = &drv;
  VkPhysicalDeviceProperties2 p2{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2};
  p2.pNext = &sg;
  vkGetPhysicalDeviceProperties2(phys_, &p2);
  const VkPhysicalDeviceProperties& p = p2.properties;
  info_.name = p.deviceName;
  info_.driver = std::string(drv.driverName) + " " + drv.driverInfo;
  info_.type = type_name(p.deviceType);
  info_.is_cpu = p.deviceType == VK_PHYSICAL_DEVICE_TYPE_CPU;
  info_.vendor_id = p.vendorID;
  info_.device_id = p.deviceID;
  info_.driver_version = p.driverVersion;
  std::memcpy(info_.pipeline_cache_uuid, p.pipelineCacheUUID, 16);
  info_.api_version = p.apiVersion;
  info_.subgroup_size = sg.subgroupSize;
  // Every reduction (batch norm, losses, BA accumulation, bias gradients) sums in subgroups first.
  info_.subgroup_arithmetic = (sg.supportedStages & VK_SHADER_STAGE_COMPUTE_BIT) &&
                              (sg.supportedOperations & VK_SUBGROUP_FEATURE_ARITHMETIC_BIT);
  if (const char* k = std::getenv("VKDBA_KERNELS")) info_.kernels = parse_kernel_choice(k, "VKDBA_KERNELS");
  info_.max_storage_range = p.limits.maxStorageBufferRange;
  info_.max_texel_elements = p.limits.maxTexelBufferElements;
  info_.min_storage_align = p.limits.minStorageBufferOffsetAlignment;
  info_.min_texel_align = p.limits.minTexelBufferOffsetAlignment;
  info_.max_shared_bytes = p.limits.maxComputeSharedMemorySize;
  info_.max_workgroup_invocations = p.limits.maxComputeWorkGroupInvocations;
  info_.max_push_bytes = p.limits.maxPushConstantsSize;
  for (int i = 0; i < 3; ++i) info_.max_groups[i] = p.limits.maxComputeWorkGroupCount[i];
  info_.timestamp_period_ns = p.limits.timestampPeriod;
  VkPhysicalDeviceMaintenance3Properties m3{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_MAINTENANCE_3_PROPERTIES};
  VkPhysicalDeviceProperties2 p3{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2};
  p3.pNext = &m3;
  vkGetPhysicalDeviceProperties2(phys_, &p3);
  info_.max_alloc = m3.maxMemoryAllocationSize;
  driver_storage_range_ = info_.max_storage_range;
  driver_texel_elements_ = info_.max_texel_elements;
  if (const char* lim = std::getenv("VKDBA_MAX_BINDING_BYTES"); lim && *lim) {
    char* end = nullptr;
    const unsigned long long b = std::strtoull(lim, &end, 10);
    if (!end || *end || b < 1024) fail("VKDBA_MAX_BINDING_BYTES must be a byte count of at least 1024, not '", lim, "'");
    set_binding_limit(b);
  }

  // A queue family with compute.
  uint32_t nq = 0;
  vkGetPhysicalDeviceQueueFamilyProperties(phys_, &nq, nullptr);
  std::vector<VkQueueFamilyProperties> qf(nq);
  vkGetPhysicalDeviceQueueFamilyProperties(phys_, &nq, qf.data());
  int fam = -1;
  for (uint32_t i = 0; i < nq; ++i)  // prefer a compute-only family (async compute on GPUs)
    if ((qf[i].queueFlags & VK_QUEUE_COMPUTE_BIT) && !(qf[i].queueFlags & VK_QUEUE_GRAPHICS_BIT)) { fam = static_cast<int>(i); break; }
  for (uint32_t i = 0; i < nq && fam < 0; ++i)
    if (qf[i].queueFlags & VK_QUEUE_COMPUTE_BIT) fam = static_cast<int>(i);
  if (fam < 0) fail("device ", info_.name, " has no compute queue");
  family_ = static_cast<uint32_t>(fam);
  info_.timestamps = qf[family_].timestampValidBits > 0 && p.limits.timestampComputeAndGraphics;
}

// The logical device with the extensions and features the shaders use, and its queue.
void Device::create_logical_device() {
  uint32_t ne = 0;
  vkEnumerateDeviceExtensionProperties(phys_, nullptr, &ne, nullptr);
  std::vector<VkExtensionProperties> exts(ne);
  vkEnumerateDeviceExtensionProperties(phys_, nullptr, &ne, exts.data());
  auto has_ext = [&](const char* n) {
    return std::any_of(exts.begin(), exts.end(), [&](auto& e) { return std::strcmp(e.extensionName, n) == 0; });
  };
  if (!info_.subgroup_arithmetic)
    fail("device ", info_.name, " lacks subgroup arithmetic in compute shaders (VK_SUBGROUP_FEATURE_ARITHMETIC_BIT), ",
         "which vkdba's reductions need");
  if (!has_ext(VK_KHR_PUSH_DESCRIPTOR_EXTENSION_NAME))
    fail("device ", info_.name, " lacks ", VK_KHR_PUSH_DESCRIPTOR_EXTENSION_NAME, ", which vkdba needs");
  std::vector<const char*> dexts = {VK_KHR_PUSH_DESCRIPTOR_EXTENSION_NAME};
  // Native float atomic adds (scatter gradients of bilinear sampling) where the driver has them;
  // shaders fall back to compare-and-swap otherwise. VKDBA_FLOAT_ATOMICS=0 forces the fallback.
  VkPhysicalDeviceShaderAtomicFloatFeaturesEXT af{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SHADER_ATOMIC_FLOAT_FEATURES_EXT};
  if (has_ext(VK_EXT_SHADER_ATOMIC_FLOAT_EXTENSION_NAME)) {
    VkPhysicalDeviceFeatures2 f2{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_FEATURES_2};
    f2.pNext = &af;
    vkGetPhysicalDeviceFeatures2(phys_, &f2);
  }
  const char* fa_env = std::getenv("VKDBA_FLOAT_ATOMICS");
  info_.float_atomic_add = af.shaderBufferFloat32AtomicAdd == VK_TRUE && !(fa_env && std::strcmp(fa_env, "0") == 0);
  if (info_.float_atomic_add) dexts.push_back(VK_EXT_SHADER_ATOMIC_FLOAT_EXTENSION_NAME);

  float prio = 1.0f;
  VkDeviceQueueCreateInfo qci{VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
  qci.queueFamilyIndex = family_;
  qci.queueCount = 1;
  qci.pQueuePriorities = &prio;
  VkPhysicalDeviceVulkan12Features f12{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_VULKAN_1_2_FEATURES};
  VkPhysicalDeviceVulkan11Features f11{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_VULKAN_1_1_FEATURES};
  f12.pNext = &f11;
  VkPhysicalDeviceFeatures2 fq{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_FEATURES_2};
  fq.pNext = &f12;
  vkGetPhysicalDeviceFeatures2(phys_, &fq);
  // Only what the shaders use.
  VkPhysicalDeviceVulkan12Features e12{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_VULKAN_1_2_FEATURES};
  e12.scalarBlockLayout = f12.scalarBlockLayout;
  e12.shaderFloat16 = VK_FALSE;
  VkPhysicalDeviceShaderAtomicFloatFeaturesEXT eaf{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SHADER_ATOMIC_FLOAT_FEATURES_EXT};
  eaf.shaderBufferFloat32AtomicAdd = VK_TRUE;
  if (info_.float_atomic_add) e12.pNext = &eaf;
  VkPhysicalDeviceFeatures2 ef{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_FEATURES_2};
  ef.pNext = &e12;
  ef.features.shaderInt64 = fq.features.shaderInt64;
  VkDeviceCreateInfo dci{VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
  dci.pNext = &ef;
  dci.queueCreateInfoCount = 1;
  dci.pQueueCreateInfos = &qci;
  dci.enabledExtensionCount = static_cast<uint32_t>(dexts.size());
  dci.ppEnabledExtensionNames = dexts.data();
  VK_CHECK(vkCreateDevice(phys_, &dci, nullptr, &dev_));
  vkGetDeviceQueue(dev_, family_, 0, &queue_);
  push_descriptor = reinterpret_cast<PFN_vkCmdPushDescriptorSetKHR>(vkGetDeviceProcAddr(dev_, "vkCmdPushDescriptorSetKHR"));
  if (!push_descriptor) fail("vkCmdPushDescriptorSetKHR not found on ", info_.name);
}

void Device::choose_memory() {
  vkGetPhysicalDeviceMemoryProperties(phys_, &mem_);
  // Host-visible tensors when some device-local, host-visible heap is large (>= 1 GiB).
  host_visible_ = false;
  for (uint32_t i = 0; i < mem_.memoryTypeCount; ++i) {
    auto f = mem_.memoryTypes[i].propertyFlags;
    VkMemoryPropertyFlags need = VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT | VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT;
    if ((f & need) == need && mem_.memoryHeaps[mem_.memoryTypes[i].heapIndex].size >= (1ull << 30)) host_visible_ = true;
  }
  if (info_.is_cpu) host_visible_ = true;
  // Exercises the discrete-GPU path (device-local memory, staging copies) on any device.
  if (env_on("VKDBA_FORCE_STAGING")) host_visible_ = false;
}

Device::Device(const DeviceOptions& opts) {
  validation_ = opts.validation || env_on("VKDBA_VALIDATION");
  const bool want_profiling = opts.profiling || env_on("VKDBA_PROFILE");
  profile_mode_ = opts.profile_mode;
  for (const char* var : {"VKDBA_PROFILE", "VKDBA_PROFILE_MODE"}) {
    const char* v = std::getenv(var);
    if (!v || !*v) continue;
    const std::string m = v;
    if (m == "bracket") profile_mode_ = ProfileMode::Bracket;
    else if (m == "serial") profile_mode_ = ProfileMode::Serial;
    else if (std::strcmp(var, "VKDBA_PROFILE_MODE") == 0) fail(var, " takes serial or bracket, not '", m, "'");
  }
  create_instance(opts);
  pick_physical_device(opts);
  read_device_info();
  create_logical_device();
  VkCommandPoolCreateInfo pci{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
  pci.flags = VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT;
  pci.queueFamilyIndex = family_;
  VK_CHECK(vkCreateCommandPool(dev_, &pci, nullptr, &pool_));
  choose_memory();

  profiler_ = std::make_unique<Profiler>();
  profiling_ = want_profiling && info_.timestamps;
  if (opts.log)
    std::fprintf(stderr, "vkdba: device %s%s%s\n", info_.summary().c_str(), validation_ ? ", validation on" : "",
                 !profiling_                                 ? ""
                 : profile_mode_ == ProfileMode::Bracket ? ", profiling on (bracket)"
                                                         : ", profiling on (serial)");
  // Last: it may start building the pipelines an earlier run of this program used.
  pipelines_ = std::make_unique<PipelineCache>(*this, opts.pipeline_cache, opts.log);
}

Device::~Device() {
  if (dev_) vkDeviceWaitIdle(dev_);
  pipelines_.reset();
  if (pool_) vkDestroyCommandPool(dev_, pool_, nullptr);
  if (dev_) vkDestroyDevice(dev_, nullptr);
  if (messenger_) {
    auto destroy = reinterpret_cast<PFN_vkDestroyDebugUtilsMessengerEXT>(
        vkGetInstanceProcAddr(instance_, "vkDestroyDebugUtilsMessengerEXT"));
    if (destroy) destroy(instance_, messenger_, nullptr);
  }
  if (instance_) vkDestroyInstance(instance_, nullptr);
}

uint32_t Device::memory_type(uint32_t bits, VkMemoryPropertyFlags want) const {
  for (uint32_t i = 0; i < mem_.memoryTypeCount; ++i)
    if ((bits & (1u << i)) && (mem_.memoryTypes[i].propertyFlags & want) == want) return i;
  return UINT32_MAX;
}

void Device::note_alloc(int64_t delta) {
  allocated_ = static_cast<uint64_t>(static_cast<int64_t>(allocated_) + delta);
  peak_ = std::max(peak_, allocated_);
}

void Device::run_now(const std::function<void(VkCommandBuffer)>& fn) {
  VkCommandBufferAllocateInfo ai{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
  ai.commandPool = pool_;
  ai.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
  ai.commandBufferCount = 1;
  VkCommandBuffer cb;
  VK_CHECK(vkAllocateCommandBuffers(dev_, &ai, &cb));
  VkCommandBufferBeginInfo bi{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
  bi.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
  VK_CHECK(vkBeginCommandBuffer(cb, &bi));
  // Order against everything submitted before (a compute write read back by a copy, say).
  VkMemoryBarrier mb{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  mb.srcAccessMask = VK_ACCESS_MEMORY_WRITE_BIT;
  mb.dstAccessMask = VK_ACCESS_MEMORY_READ_BIT | VK_ACCESS_MEMORY_WRITE_BIT;
  vkCmdPipelineBarrier(cb, VK_PIPELINE_STAGE_ALL_COMMANDS_BIT, VK_PIPELINE_STAGE_ALL_COMMANDS_BIT, 0, 1, &mb, 0,
                       nullptr, 0, nullptr);
  fn(cb);
  VK_CHECK(vkEndCommandBuffer(cb));
  VkFenceCreateInfo fci{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
  VkFence fence;
  VK_CHECK(vkCreateFence(dev_, &fci, nullptr, &fence));
  VkSubmitInfo si{VK_STRUCTURE_TYPE_SUBMIT_INFO};
  si.commandBufferCount = 1;
  si.pCommandBuffers = &cb;
  VK_CHECK(vkQueueSubmit(queue_, 1, &si, fence));
  VK_CHECK(vkWaitForFences(dev_, 1, &fence, VK_TRUE, UINT64_MAX));
  vkDestroyFence(dev_, fence, nullptr);
  vkFreeCommandBuffers(dev_, pool_, 1, &cb);
}

void Device::set_binding_limit(uint64_t bytes) {
  info_.max_storage_range = bytes ? std::min(driver_storage_range_, bytes) : driver_storage_range_;
  info_.max_texel_elements = bytes ? std::min(driver_texel_elements_, bytes / 4) : driver_texel_elements_;
}

void Device::wait_idle() { VK_CHECK(vkQueueWaitIdle(queue_)); }

size_t Device::validation_message_count() const {
  std::lock_guard<std::mutex> l(msg_mutex_);
  return messages_.size();
}
std::vector<std::string> Device::take_validation_messages() {
  std::lock_guard<std::mutex> l(msg_mutex_);
  return std::exchange(messages_, {});
}
void Device::add_validation_message(std::string m) {
  std::lock_guard<std::mutex> l(msg_mutex_);
  messages_.push_back(std::move(m));
}

}  // namespace vkdba
