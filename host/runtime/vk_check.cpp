#include "host/runtime/vk_check.h"

#include <string>

namespace vkdba {

const char* vk_result_name(VkResult r) {
  switch (r) {
#define C(x) case x: return #x;
    C(VK_SUCCESS) C(VK_NOT_READY) C(VK_TIMEOUT) C(VK_INCOMPLETE)
    C(VK_ERROR_OUT_OF_HOST_MEMORY) C(VK_ERROR_OUT_OF_DEVICE_MEMORY)
    C(VK_ERROR_INITIALIZATION_FAILED) C(VK_ERROR_DEVICE_LOST) C(VK_ERROR_MEMORY_MAP_FAILED)
    C(VK_ERROR_LAYER_NOT_PRESENT) C(VK_ERROR_EXTENSION_NOT_PRESENT) C(VK_ERROR_FEATURE_NOT_PRESENT)
    C(VK_ERROR_INCOMPATIBLE_DRIVER) C(VK_ERROR_TOO_MANY_OBJECTS) C(VK_ERROR_FORMAT_NOT_SUPPORTED)
    C(VK_ERROR_FRAGMENTED_POOL) C(VK_ERROR_UNKNOWN)
#undef C
    default: return "VK_ERROR_(other)";
  }
}

void vk_fail(VkResult r, const char* what, const char* file, int line) {
  std::string hint;
  if (r == VK_ERROR_OUT_OF_DEVICE_MEMORY || r == VK_ERROR_OUT_OF_HOST_MEMORY)
    hint = " (out of memory: reduce the batch or image size)";
  else if (r == VK_ERROR_DEVICE_LOST)
    hint = " (the GPU reset or the driver timed out a submit)";
  else if (r == VK_ERROR_INCOMPATIBLE_DRIVER)
    hint = " (no Vulkan driver: install mesa-vulkan-drivers or the GPU vendor's driver)";
  fail("Vulkan call failed: ", what, " returned ", vk_result_name(r), hint, " [", file, ":", line, "]");
}

}  // namespace vkdba
