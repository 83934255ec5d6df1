#pragma once
// safetensors: 8-byte little-endian header length, a JSON header naming each tensor's dtype,
// shape and byte range, then the raw data. PyTorch users already have tools for it.
// Tensors are held as float32 (F32 on disk; F64/F16/I32/I64 are converted on read).
//
// Integrity: the writer adds the metadata key "crc32", a JSON object of one CRC-32 per tensor
// (of its bytes on disk) and one for the rest of the header ("__header__": every tensor's name,
// dtype, shape and byte range, and every other metadata key and value). The reader verifies
// them when present, naming the tensor and its byte range, or the header, that do not match;
// files from other tools have no "crc32" and read as before (TensorFile::verified false).
#include <cstddef>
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
  std::string source;     // the path it was read from, for messages
  bool verified = false;  // read_safetensors found and matched the checksums
};

TensorFile read_safetensors(const std::string& path);
// Written to path + ".tmp", fsynced and renamed (io::AtomicFile), so a crash never leaves a
// half-written file and a failed write leaves neither the temporary file nor a changed path.
void write_safetensors(const std::string& path, const TensorFile& f);

// CRC-32 (the zlib / PNG polynomial), continued from crc (0 to start).
uint32_t crc32(const void* data, size_t bytes, uint32_t crc = 0);

std::string shape_str(const std::vector<int64_t>& shape);

}  // namespace vkdba
