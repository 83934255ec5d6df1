#pragma once
// safetensors: 8-byte little-endian header length, a JSON header naming each tensor's dtype,
// shape and byte range, then the raw data. PyTorch users already have tools for it.
// Tensors are held as float32 (F32 on disk; F64/F16/I32/I64 are converted on read).
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace vkdba {

struct HostTensor {
  std::vector<int64_t> shape;
  std::vector<float> data;
  int64_t numel() const;
};

struct TensorFile {
  std::map<std::string, HostTensor> tensors;
  std::map<std::string, std::string> metadata;

  // Throws Error naming the tensor (and the file it came from) when absent or of another shape.
  const HostTensor& get(const std::string& name) const;
  const HostTensor& get(const std::string& name, const std::vector<int64_t>& shape) const;
  bool has(const std::string& name) const { return tensors.count(name) != 0; }
  std::string source;  // the path it was read from, for messages
};

TensorFile read_safetensors(const std::string& path);
// Written to path + ".tmp" and renamed, so a crash never leaves a half-written file.
void write_safetensors(const std::string& path, const TensorFile& f);

std::string shape_str(const std::vector<int64_t>& shape);

}  // namespace vkdba
