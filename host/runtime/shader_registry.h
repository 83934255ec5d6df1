#pragma once
// Every shaders/*.comp (and each declared variant) is compiled to SPIR-V at build time and
// embedded; the generated registry maps its name to the words.
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

namespace vkdba {

struct ShaderEntry {
  const char* name;
  const uint32_t* words;
  size_t count;
};

const std::span<const ShaderEntry> shader_registry();
// Throws Error naming the shader when it is not in the registry.
const ShaderEntry& find_shader(std::string_view name);

}  // namespace vkdba
