#include "host/runtime/pipeline_disk.h"

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <system_error>

namespace vkdba {

namespace fs = std::filesystem;

// Layout: magic, format version, identity, payload size and checksum, then the payload (the
// driver's blob, then each program's keys), all little-endian host order.
static constexpr char kMagic[8] = {'v', 'k', 'd', 'b', 'a', 'p', 'c', '\n'};
static constexpr uint32_t kFormat = 2;
static constexpr size_t kHeaderBytes = 8 + 4 + 12 + 16 + 8 + 8;

static uint64_t fnv1a(const uint8_t* p, size_t n) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 0x100000001b3ull;
  return h;
}

std::string pipeline_cache_file(const CacheIdentity& id, const std::string& setting) {
  std::string dir = setting;
  if (dir.empty())
    if (const char* e = std::getenv("VKDBA_PIPELINE_CACHE")) dir = e;
  if (dir == "off" || dir == "0") return "";
  if (dir.empty()) {
    if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) dir = std::string(x) + "/vkdba";
    else if (const char* h = std::getenv("HOME"); h && *h) dir = std::string(h) + "/.cache/vkdba";
    else return "";
  }
  char name[96];
  int n = std::snprintf(name, sizeof name, "pipelines-%04x-%04x-", id.vendor_id, id.device_id);
  for (int i = 0; i < 16; ++i) n += std::snprintf(name + n, sizeof name - n, "%02x", id.uuid[i]);
  std::snprintf(name + n, sizeof name - n, ".bin");
  return (fs::path(dir) / name).string();
}

namespace {

struct Writer {
  std::vector<uint8_t> b;
  void u32(uint32_t v) { bytes(&v, 4); }
  void u64(uint64_t v) { bytes(&v, 8); }
  void bytes(const void* p, size_t n) {
    auto* c = static_cast<const uint8_t*>(p);
    b.insert(b.end(), c, c + n);
  }
  void str(const std::string& s) {
    u32(static_cast<uint32_t>(s.size()));
    bytes(s.data(), s.size());
  }
};

struct Reader {
  const uint8_t* p;
  size_t n, at = 0;
  bool ok = true;
  bool take(void* dst, size_t k) {
    if (!ok || n - at < k) return ok = false;
    std::memcpy(dst, p + at, k);
    at += k;
    return true;
  }
  uint32_t u32() {
    uint32_t v = 0;
    take(&v, 4);
    return v;
  }
  uint64_t u64() {
    uint64_t v = 0;
    take(&v, 8);
    return v;
  }
  // A count of items of at least `min_bytes` each must fit in what is left.
  uint64_t count(uint64_t v, size_t min_bytes) {
    if (v > (n - at) / min_bytes) ok = false;
    return ok ? v : 0;
  }
  std::string str() {
    uint64_t k = count(u32(), 1);
    std::string s(k, '\0');
    take(s.data(), k);
    return s;
  }
};

}  // namespace

std::optional<CacheContents> read_pipeline_cache(const std::string& path, const CacheIdentity& id,
                                                 std::string& warning) {
  warning.clear();
  std::error_code ec;
  if (path.empty() || !fs::exists(path, ec)) return std::nullopt;
  std::ifstream f(path, std::ios::binary);
  std::vector<uint8_t> data((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  auto bad = [&](const std::string& why) {
    warning = "vkdba: ignoring pipeline cache " + path + ": " + why;
    return std::nullopt;
  };
  if (!f.good() && !f.eof()) return bad("cannot be read");
  if (data.size() < kHeaderBytes || std::memcmp(data.data(), kMagic, 8) != 0) return bad("not a vkdba pipeline cache");
  Reader h{data.data(), kHeaderBytes, 8};
  if (uint32_t v = h.u32(); v != kFormat) return bad("format " + std::to_string(v) + ", expected " + std::to_string(kFormat));
  CacheIdentity fid;
  fid.vendor_id = h.u32();
  fid.device_id = h.u32();
  fid.driver_version = h.u32();
  h.take(fid.uuid, 16);
  if (fid.vendor_id != id.vendor_id || fid.device_id != id.device_id || std::memcmp(fid.uuid, id.uuid, 16) != 0)
    return bad("written for another device (pipelineCacheUUID or vendor/device id differs)");
  if (fid.driver_version != id.driver_version) return bad("written by another driver version");
  const uint64_t payload = h.u64(), sum = h.u64();
  if (payload != data.size() - kHeaderBytes) return bad("truncated or padded (size differs from its header)");
  if (fnv1a(data.data() + kHeaderBytes, payload) != sum) return bad("corrupt (checksum mismatch)");

  Reader r{data.data() + kHeaderBytes, payload};
  CacheContents c;
  c.driver_blob.resize(r.count(r.u64(), 1));
  r.take(c.driver_blob.data(), c.driver_blob.size());
  for (uint64_t np = r.count(r.u32(), 8); np > 0 && r.ok; --np) {
    std::string prog = r.str();
    auto& keys = c.programs[prog];
    for (uint64_t nk = r.count(r.u32(), 12); nk > 0 && r.ok; --nk) {
      ListedPipeline k;
      k.key.first = r.str();
      k.key.second.resize(r.count(r.u32(), 4));
      for (auto& s : k.key.second) s = r.u32();
      k.idle = r.u32();
      keys.push_back(std::move(k));
    }
  }
  if (!r.ok || r.at != r.n) return bad("corrupt (malformed contents)");
  return c;
}

bool write_pipeline_cache(const std::string& path, const CacheIdentity& id, const CacheContents& c,
                          std::string& warning) {
  warning.clear();
  Writer p;
  p.u64(c.driver_blob.size());
  p.bytes(c.driver_blob.data(), c.driver_blob.size());
  p.u32(static_cast<uint32_t>(c.programs.size()));
  for (auto& [prog, keys] : c.programs) {
    p.str(prog);
    p.u32(static_cast<uint32_t>(keys.size()));
    for (auto& [key, idle] : keys) {
      p.str(key.first);
      p.u32(static_cast<uint32_t>(key.second.size()));
      for (uint32_t s : key.second) p.u32(s);
      p.u32(idle);
    }
  }
  Writer h;
  h.bytes(kMagic, 8);
  h.u32(kFormat);
  h.u32(id.vendor_id);
  h.u32(id.device_id);
  h.u32(id.driver_version);
  h.bytes(id.uuid, 16);
  h.u64(p.b.size());
  h.u64(fnv1a(p.b.data(), p.b.size()));

  const fs::path target(path);
  std::error_code ec;
  if (target.has_parent_path()) fs::create_directories(target.parent_path(), ec);
  // A name of its own per process: two processes saving at once each rename a whole file.
  const std::string tmp = path + ".tmp" + std::to_string(::getpid());
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    f.write(reinterpret_cast<const char*>(h.b.data()), static_cast<std::streamsize>(h.b.size()));
    f.write(reinterpret_cast<const char*>(p.b.data()), static_cast<std::streamsize>(p.b.size()));
    f.flush();
    if (!f) {
      fs::remove(tmp, ec);
      warning = "vkdba: cannot write the pipeline cache " + path + " (via " + tmp + ")";
      return false;
    }
  }
  fs::rename(tmp, target, ec);
  if (ec) {
    fs::remove(tmp, ec);
    warning = "vkdba: cannot write the pipeline cache " + path + ": " + ec.message();
    return false;
  }
  return true;
}

std::string program_name() {
  std::error_code ec;
  fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec && !exe.filename().empty()) return exe.filename().string();
  return "vkdba";
}

}  // namespace vkdba
