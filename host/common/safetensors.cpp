#include "host/common/safetensors.h"

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "host/common/error.h"

namespace vkdba {

int64_t HostTensor::numel() const {
  int64_t n = 1;
  for (auto d : shape) n *= d;
  return n;
}

std::string shape_str(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? "," : "") + std::to_string(shape[i]);
  return s + "]";
}

const HostTensor& TensorFile::get(const std::string& name) const {
  auto it = tensors.find(name);
  if (it == tensors.end()) fail("tensor '", name, "' missing", source.empty() ? "" : " in ", source);
  return it->second;
}

const HostTensor& TensorFile::get(const std::string& name, const std::vector<int64_t>& shape) const {
  const HostTensor& t = get(name);
  if (t.shape != shape)
    fail("tensor '", name, "'", source.empty() ? "" : " in " + source, " has shape ",
         shape_str(t.shape), ", expected ", shape_str(shape));
  return t;
}

static float half_to_float(uint16_t h) {
  uint32_t sign = (h & 0x8000u) << 16, exp = (h >> 10) & 0x1f, man = h & 0x3ff, bits;
  if (exp == 0) {
    if (man == 0) bits = sign;
    else {
      exp = 127 - 15 + 1;
      while (!(man & 0x400)) { man <<= 1; --exp; }
      bits = sign | (exp << 23) | ((man & 0x3ff) << 13);
    }
  } else if (exp == 31) bits = sign | 0x7f800000u | (man << 13);
  else bits = sign | ((exp + 127 - 15) << 23) | (man << 13);
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

TensorFile read_safetensors(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail("cannot open safetensors file ", path);
  in.seekg(0, std::ios::end);
  const uint64_t file_size = static_cast<uint64_t>(in.tellg());
  in.seekg(0);
  uint64_t hlen = 0;
  if (file_size < 8 || !in.read(reinterpret_cast<char*>(&hlen), 8))
    fail(path, ": too short to be a safetensors file");
  if (hlen > file_size - 8) fail(path, ": header length ", hlen, " exceeds the file size ", file_size);
  std::string header(hlen, '\0');
  in.read(header.data(), static_cast<std::streamsize>(hlen));
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(header);
  } catch (const std::exception& e) {
    fail(path, ": header is not valid JSON: ", e.what());
  }
  const uint64_t data_start = 8 + hlen, data_size = file_size - data_start;
  TensorFile f;
  f.source = path;
  for (auto& [name, v] : j.items()) {
    if (name == "__metadata__") {
      for (auto& [k, m] : v.items()) f.metadata[k] = m.is_string() ? m.get<std::string>() : m.dump();
      continue;
    }
    HostTensor t;
    std::string dtype;
    uint64_t b0, b1;
    try {
      dtype = v.at("dtype").get<std::string>();
      t.shape = v.at("shape").get<std::vector<int64_t>>();
      b0 = v.at("data_offsets").at(0).get<uint64_t>();
      b1 = v.at("data_offsets").at(1).get<uint64_t>();
    } catch (const std::exception& e) {
      fail(path, ": tensor '", name, "' has a malformed header entry: ", e.what());
    }
    size_t es = dtype == "F32" || dtype == "I32" ? 4 : dtype == "F64" || dtype == "I64" ? 8
              : dtype == "F16" ? 2 : dtype == "U8" ? 1 : 0;
    if (!es) fail(path, ": tensor '", name, "' has unsupported dtype ", dtype);
    const uint64_t n = static_cast<uint64_t>(t.numel());
    if (b1 < b0 || b1 > data_size || b1 - b0 != n * es)
      fail(path, ": tensor '", name, "' of shape ", shape_str(t.shape), " and dtype ", dtype,
           " has byte range [", b0, ",", b1, ") that does not fit its size or the file");
    std::vector<char> raw(b1 - b0);
    in.seekg(static_cast<std::streamoff>(data_start + b0));
    if (!in.read(raw.data(), static_cast<std::streamsize>(raw.size())))
      fail(path, ": truncated while reading tensor '", name, "'");
    t.data.resize(n);
    for (uint64_t i = 0; i < n; ++i) {
      const char* p = raw.data() + i * es;
      if (dtype == "F32") std::memcpy(&t.data[i], p, 4);
      else if (dtype == "F64") { double d; std::memcpy(&d, p, 8); t.data[i] = static_cast<float>(d); }
      else if (dtype == "I32") { int32_t d; std::memcpy(&d, p, 4); t.data[i] = static_cast<float>(d); }
      else if (dtype == "I64") { int64_t d; std::memcpy(&d, p, 8); t.data[i] = static_cast<float>(d); }
      else if (dtype == "F16") { uint16_t d; std::memcpy(&d, p, 2); t.data[i] = half_to_float(d); }
      else t.data[i] = static_cast<uint8_t>(*p);
    }
    f.tensors.emplace(name, std::move(t));
  }
  return f;
}

void write_safetensors(const std::string& path, const TensorFile& f) {
  nlohmann::json j = nlohmann::json::object();
  if (!f.metadata.empty()) j["__metadata__"] = f.metadata;
  uint64_t off = 0;
  for (auto& [name, t] : f.tensors) {
    if (static_cast<int64_t>(t.data.size()) != t.numel())
      fail("tensor '", name, "' has ", t.data.size(), " values but shape ", shape_str(t.shape));
    uint64_t bytes = t.data.size() * 4;
    j[name] = {{"dtype", "F32"}, {"shape", t.shape}, {"data_offsets", {off, off + bytes}}};
    off += bytes;
  }
  std::string header = j.dump();
  while ((header.size() + 8) % 8) header += ' ';  // data starts 8-byte aligned
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) fail("cannot write ", tmp);
    uint64_t hlen = header.size();
    out.write(reinterpret_cast<const char*>(&hlen), 8);
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    for (auto& [name, t] : f.tensors)
      out.write(reinterpret_cast<const char*>(t.data.data()), static_cast<std::streamsize>(t.data.size() * 4));
    out.flush();
    if (!out) fail("failed writing ", tmp, " (disk full?)");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) fail("cannot rename ", tmp, " to ", path, ": ", ec.message());
}

}  // namespace vkdba
