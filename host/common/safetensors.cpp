#include "host/common/safetensors.h"

#include <array>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "host/common/error.h"
#include "host/common/file_io.h"

namespace vkdba {

static const char* const kCrcKey = "crc32";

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

namespace {

// The slicing-by-8 tables of the reflected CRC-32 polynomial 0xEDB88320.
const std::array<std::array<uint32_t, 256>, 8>& crc_tables() {
  static const auto tables = [] {
    std::array<std::array<uint32_t, 256>, 8> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[0][i] = c;
    }
    for (int s = 1; s < 8; ++s)
      for (int i = 0; i < 256; ++i) t[s][i] = (t[s - 1][i] >> 8) ^ t[0][t[s - 1][i] & 0xff];
    return t;
  }();
  return tables;
}

struct Entry {
  std::string dtype;
  std::vector<int64_t> shape;
  uint64_t b0 = 0, b1 = 0;
};

// What the "__header__" checksum covers: every tensor entry and every metadata pair except
// "crc32" itself, in name order (both maps are sorted), each field NUL-terminated.
uint32_t header_crc(const std::map<std::string, Entry>& entries, const std::map<std::string, std::string>& metadata) {
  std::string s;
  for (const auto& [name, e] : entries) {
    s += name + '\0' + e.dtype + '\0' + shape_str(e.shape) + '\0' + std::to_string(e.b0) + '\0' +
         std::to_string(e.b1) + '\0';
  }
  for (const auto& [k, v] : metadata)
    if (k != kCrcKey) s += k + '\0' + v + '\0';
  return crc32(s.data(), s.size());
}

std::string hex8(uint32_t v) {
  char b[16];
  std::snprintf(b, sizeof b, "%08x", v);
  return b;
}

// Checks the stored checksums against the computed ones; fails naming what differs.
void verify(const std::string& path, const std::string& stored_json, const std::map<std::string, Entry>& entries,
            const std::map<std::string, uint32_t>& computed, uint32_t header, uint64_t data_start) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(stored_json);
  } catch (const std::exception& e) {
    fail(path, ": the metadata key '", kCrcKey, "' is not a JSON object of checksums: ", e.what());
  }
  if (!j.is_object()) fail(path, ": the metadata key '", kCrcKey, "' is not a JSON object of checksums");
  auto stored = [&](const std::string& name) {
    auto it = j.find(name);
    if (it == j.end() || !it->is_string()) fail(path, ": no checksum for '", name, "' in '", kCrcKey, "'");
    return it->get<std::string>();
  };
  const std::string h = stored("__header__");
  if (h != hex8(header))
    fail(path, ": the header (tensor names, shapes, byte ranges and metadata) fails its CRC-32 check (stored ", h,
         ", computed ", hex8(header), "): the file is corrupt");
  for (const auto& [name, crc] : computed) {
    const std::string c = stored(name);
    if (c != hex8(crc)) {
      const Entry& e = entries.at(name);
      fail(path, ": tensor '", name, "' (file bytes [", data_start + e.b0, ", ", data_start + e.b1,
           ")) fails its CRC-32 check (stored ", c, ", computed ", hex8(crc), "): the file is corrupt");
    }
  }
  for (auto it = j.begin(); it != j.end(); ++it)
    if (it.key() != "__header__" && !computed.count(it.key()))
      fail(path, ": '", kCrcKey, "' has a checksum for tensor '", it.key(), "', which the file lacks");
}

void convert(const std::vector<char>& raw, const std::string& dtype, size_t es, std::vector<float>& out) {
  const uint64_t n = out.size();
  for (uint64_t i = 0; i < n; ++i) {
    const char* p = raw.data() + i * es;
    if (dtype == "F32") std::memcpy(&out[i], p, 4);
    else if (dtype == "F64") { double d; std::memcpy(&d, p, 8); out[i] = static_cast<float>(d); }
    else if (dtype == "I32") { int32_t d; std::memcpy(&d, p, 4); out[i] = static_cast<float>(d); }
    else if (dtype == "I64") { int64_t d; std::memcpy(&d, p, 8); out[i] = static_cast<float>(d); }
    else if (dtype == "F16") { uint16_t d; std::memcpy(&d, p, 2); out[i] = half_to_float(d); }
    else out[i] = static_cast<uint8_t>(*p);
  }
}

}  // namespace

uint32_t crc32(const void* data, size_t bytes, uint32_t crc) {
  const auto& t = crc_tables();
  const auto* p = static_cast<const uint8_t*>(data);
  crc = ~crc;
  for (; bytes >= 8; p += 8, bytes -= 8) {
    uint32_t a, b;  // little-endian words, as every platform we build for is
    std::memcpy(&a, p, 4);
    std::memcpy(&b, p + 4, 4);
    a ^= crc;
    crc = t[7][a & 0xff] ^ t[6][(a >> 8) & 0xff] ^ t[5][(a >> 16) & 0xff] ^ t[4][a >> 24] ^ t[3][b & 0xff] ^
          t[2][(b >> 8) & 0xff] ^ t[1][(b >> 16) & 0xff] ^ t[0][b >> 24];
  }
  for (; bytes > 0; --bytes) crc = t[0][(crc ^ *p++) & 0xff] ^ (crc >> 8);
  return ~crc;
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
  if (!j.is_object()) fail(path, ": header is not a JSON object");
  const uint64_t data_start = 8 + hlen, data_size = file_size - data_start;
  TensorFile f;
  f.source = path;
  std::map<std::string, Entry> entries;
  std::map<std::string, uint32_t> crcs;
  for (auto& [name, v] : j.items()) {
    if (name == "__metadata__") {
      if (!v.is_object()) fail(path, ": __metadata__ is not a JSON object");
      for (auto& [k, m] : v.items()) f.metadata[k] = m.is_string() ? m.get<std::string>() : m.dump();
      continue;
    }
    HostTensor t;
    Entry e;
    try {
      e.dtype = v.at("dtype").get<std::string>();
      e.shape = v.at("shape").get<std::vector<int64_t>>();
      e.b0 = v.at("data_offsets").at(0).get<uint64_t>();
      e.b1 = v.at("data_offsets").at(1).get<uint64_t>();
    } catch (const std::exception& ex) {
      fail(path, ": tensor '", name, "' has a malformed header entry: ", ex.what());
    }
    t.shape = e.shape;
    for (auto d : t.shape)
      if (d < 0) fail(path, ": tensor '", name, "' has a negative dimension in its shape ", shape_str(t.shape));
    const std::string& dtype = e.dtype;
    size_t es = dtype == "F32" || dtype == "I32" ? 4 : dtype == "F64" || dtype == "I64" ? 8
              : dtype == "F16" ? 2 : dtype == "U8" ? 1 : 0;
    if (!es) fail(path, ": tensor '", name, "' has unsupported dtype ", dtype);
    const uint64_t n = static_cast<uint64_t>(t.numel());
    if (e.b1 < e.b0 || e.b1 > data_size || e.b1 - e.b0 != n * es)
      fail(path, ": tensor '", name, "' of shape ", shape_str(t.shape), " and dtype ", dtype,
           " has byte range [", e.b0, ",", e.b1, ") that does not fit its size or the file");
    std::vector<char> raw(e.b1 - e.b0);
    in.seekg(static_cast<std::streamoff>(data_start + e.b0));
    if (!in.read(raw.data(), static_cast<std::streamsize>(raw.size())))
      fail(path, ": truncated while reading tensor '", name, "'");
    crcs[name] = crc32(raw.data(), raw.size());
    t.data.resize(n);
    convert(raw, dtype, es, t.data);
    f.tensors.emplace(name, std::move(t));
    entries.emplace(name, std::move(e));
  }
  auto it = f.metadata.find(kCrcKey);
  if (it != f.metadata.end()) {
    verify(path, it->second, entries, crcs, header_crc(entries, f.metadata), data_start);
    f.metadata.erase(it);
    f.verified = true;
  }
  return f;
}

void write_safetensors(const std::string& path, const TensorFile& f) {
  std::map<std::string, Entry> entries;
  nlohmann::json crcs = nlohmann::json::object();
  uint64_t off = 0;
  for (auto& [name, t] : f.tensors) {
    if (static_cast<int64_t>(t.data.size()) != t.numel())
      fail("tensor '", name, "' has ", t.data.size(), " values but shape ", shape_str(t.shape));
    const uint64_t bytes = t.data.size() * 4;
    entries[name] = {"F32", t.shape, off, off + bytes};
    crcs[name] = hex8(crc32(t.data.data(), bytes));
    off += bytes;
  }
  std::map<std::string, std::string> metadata = f.metadata;
  metadata.erase(kCrcKey);
  crcs["__header__"] = hex8(header_crc(entries, metadata));
  metadata[kCrcKey] = crcs.dump();
  nlohmann::json j = nlohmann::json::object();
  j["__metadata__"] = metadata;
  for (auto& [name, e] : entries) j[name] = {{"dtype", e.dtype}, {"shape", e.shape}, {"data_offsets", {e.b0, e.b1}}};
  std::string header = j.dump();
  while ((header.size() + 8) % 8) header += ' ';  // data starts 8-byte aligned
  io::AtomicFile out(path);
  const uint64_t hlen = header.size();
  out.write(&hlen, 8);
  out.write(header);
  for (auto& [name, t] : f.tensors) out.write(t.data.data(), t.data.size() * 4);
  out.commit();
}

}  // namespace vkdba
