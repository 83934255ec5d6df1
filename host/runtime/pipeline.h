#pragma once
// Compute pipelines, created on first use and cached by (shader, specialization constants).
// The descriptor layout is read from the SPIR-V itself, so a dispatch that passes the wrong
// number or kind of bindings is refused before it reaches the driver.
#include <vulkan/vulkan.h>

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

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

class PipelineCache {
 public:
  explicit PipelineCache(Device& dev);
  ~PipelineCache();
  // spec[i] is the 32-bit value of constant_id i.
  Pipeline& get(const std::string& shader, const std::vector<uint32_t>& spec);
  size_t size() const { return cache_.size(); }

 private:
  Device& dev_;
  VkPipelineCache vk_cache_ = VK_NULL_HANDLE;
  std::mutex mutex_;
  std::map<std::pair<std::string, std::vector<uint32_t>>, std::unique_ptr<Pipeline>> cache_;
};

// Push-constant block size every pipeline layout declares (the Vulkan minimum limit).
constexpr uint32_t kPushBytes = 128;

}  // namespace vkdba
