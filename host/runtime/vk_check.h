#pragma once
#include <vulkan/vulkan.h>

#include "host/common/error.h"

namespace vkdba {

const char* vk_result_name(VkResult r);
// Out-of-memory results become an Error that says so, with what was being done.
[[noreturn]] void vk_fail(VkResult r, const char* what, const char* file, int line);

#define VK_CHECK(call)                                                          \
  do {                                                                          \
    VkResult vkdba_r_ = (call);                                                 \
    if (vkdba_r_ != VK_SUCCESS) ::vkdba::vk_fail(vkdba_r_, #call, __FILE__, __LINE__); \
  } while (0)

}  // namespace vkdba
