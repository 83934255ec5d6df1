#include "host/runtime/pipeline.h"

#include <cstring>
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

PipelineCache::PipelineCache(Device& dev) : dev_(dev) {
  VkPipelineCacheCreateInfo ci{VK_STRUCTURE_TYPE_PIPELINE_CACHE_CREATE_INFO};
  VK_CHECK(vkCreatePipelineCache(dev_.handle(), &ci, nullptr, &vk_cache_));
}

PipelineCache::~PipelineCache() {
  for (auto& [k, p] : cache_) {
    vkDestroyPipeline(dev_.handle(), p->pipeline, nullptr);
    vkDestroyPipelineLayout(dev_.handle(), p->layout, nullptr);
    vkDestroyDescriptorSetLayout(dev_.handle(), p->set_layout, nullptr);
  }
  vkDestroyPipelineCache(dev_.handle(), vk_cache_, nullptr);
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

Pipeline& PipelineCache::get(const std::string& shader, const std::vector<uint32_t>& spec) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto key = std::make_pair(shader, spec);
  auto it = cache_.find(key);
  if (it != cache_.end()) return *it->second;

  const ShaderEntry& e = find_shader(shader);
  auto p = std::make_unique<Pipeline>();
  p->shader = shader;
  p->iface = reflect_spirv(e.words, e.count, shader);

  std::vector<VkDescriptorSetLayoutBinding> lb;
  for (uint32_t b = 0; b < p->iface.bindings.size(); ++b)
    lb.push_back({b, vk_type(p->iface.bindings[b]), 1, VK_SHADER_STAGE_COMPUTE_BIT, nullptr});
  VkDescriptorSetLayoutCreateInfo dl{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO};
  dl.flags = VK_DESCRIPTOR_SET_LAYOUT_CREATE_PUSH_DESCRIPTOR_BIT_KHR;
  dl.bindingCount = static_cast<uint32_t>(lb.size());
  dl.pBindings = lb.data();
  VK_CHECK(vkCreateDescriptorSetLayout(dev_.handle(), &dl, nullptr, &p->set_layout));
  VkPushConstantRange pr{VK_SHADER_STAGE_COMPUTE_BIT, 0, kPushBytes};
  VkPipelineLayoutCreateInfo pl{VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO};
  pl.setLayoutCount = 1;
  pl.pSetLayouts = &p->set_layout;
  pl.pushConstantRangeCount = 1;
  pl.pPushConstantRanges = &pr;
  VK_CHECK(vkCreatePipelineLayout(dev_.handle(), &pl, nullptr, &p->layout));

  VkShaderModuleCreateInfo sm{VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO};
  sm.codeSize = e.count * 4;
  sm.pCode = e.words;
  VkShaderModule mod;
  VK_CHECK(vkCreateShaderModule(dev_.handle(), &sm, nullptr, &mod));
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
  VkResult r = vkCreateComputePipelines(dev_.handle(), vk_cache_, 1, &cp, nullptr, &p->pipeline);
  vkDestroyShaderModule(dev_.handle(), mod, nullptr);
  if (r != VK_SUCCESS) fail("creating the pipeline for shader '", shader, "' failed: ", vk_result_name(r));
  auto& ref = *p;
  cache_.emplace(key, std::move(p));
  return ref;
}

}  // namespace vkdba
