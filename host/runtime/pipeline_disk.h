#pragma once
// The pipeline cache on disk: one file per device (vendor, device id, driver version and the
// driver's pipelineCacheUUID), holding the driver's VkPipelineCache data and, per program, the
// list of pipelines (shader, specialization) it created, in first-use order, so a new process
// can build them all up front and in parallel. Written atomically (temporary file + rename);
// a corrupt or foreign file is ignored with a one-line warning naming it.
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace vkdba {

using PipelineKey = std::pair<std::string, std::vector<uint32_t>>;  // shader, specialization

// A pipeline of a program's list, with the number of runs of that program since it last used it.
struct ListedPipeline {
  PipelineKey key;
  uint32_t idle = 0;
  bool operator==(const ListedPipeline&) const = default;
};
// Runs a listed pipeline may go unused before it leaves the list.
constexpr uint32_t kMaxIdleRuns = 4;

struct CacheIdentity {
  uint32_t vendor_id = 0, device_id = 0, driver_version = 0;
  uint8_t uuid[16] = {};
};

struct CacheContents {
  std::vector<uint8_t> driver_blob;  // vkGetPipelineCacheData's bytes
  std::map<std::string, std::vector<ListedPipeline>> programs;
};

// Where the cache lives: `setting` (a directory, or "off"), else $VKDBA_PIPELINE_CACHE, else
// $XDG_CACHE_HOME/vkdba, else $HOME/.cache/vkdba. Returns the file path, or "" when disabled.
std::string pipeline_cache_file(const CacheIdentity& id, const std::string& setting);

// Reads the file. Missing: nullopt, silently. Unreadable, corrupt or written for another device
// or driver: nullopt and `warning` set to one line naming the file and the reason.
std::optional<CacheContents> read_pipeline_cache(const std::string& path, const CacheIdentity& id,
                                                 std::string& warning);

// Writes the file through a temporary in the same folder and a rename, creating the folder.
// Returns false (with `warning` set) when it cannot; the cache is an optimisation, never fatal.
bool write_pipeline_cache(const std::string& path, const CacheIdentity& id, const CacheContents& c,
                          std::string& warning);

// The running program's name (the executable's file name), which keys its pipeline list.
std::string program_name();

}  // namespace vkdba
