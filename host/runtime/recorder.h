#pragma once
// Records many dispatches into few submits. Each dispatch names what it reads and writes; a
// barrier goes in only where a dispatch touches memory an earlier, unbarriered dispatch wrote
// (or writes memory one read), so independent dispatches run back to back. Long recordings are
// split into several submits so a GPU driver's watchdog never sees one huge submit.
#include <vulkan/vulkan.h>

#include <array>
#include <cstdint>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "host/runtime/tensor.h"

namespace vkdba {

class Device;

enum class Access { Read, Write, ReadWrite };
enum class TexelFormat { None, R32F, RGBA32F };

struct Arg {
  Tensor t;
  Access access = Access::Read;
  TexelFormat texel = TexelFormat::None;  // for texel-buffer bindings: the view's format
};
inline Arg in(const Tensor& t) { return {t, Access::Read}; }
inline Arg out(const Tensor& t) { return {t, Access::Write}; }
inline Arg inout(const Tensor& t) { return {t, Access::ReadWrite}; }
inline Arg texel(const Tensor& t) { return {t, Access::Read, TexelFormat::R32F}; }
inline Arg texel4(const Tensor& t) { return {t, Access::Read, TexelFormat::RGBA32F}; }

struct Cost {
  double flops = 0, bytes = 0;
  std::string shape;  // a label for the profiler, e.g. "4x64x96x320 k3s1"
};

// Push constants as raw bytes; build from any trivially copyable struct.
struct Push {
  std::vector<uint8_t> bytes;
  Push() = default;
  template <class T>
  Push(const T& v) : bytes(sizeof(T)) { std::memcpy(bytes.data(), &v, sizeof(T)); }  // NOLINT
};

inline uint32_t spec_f(float f) {
  uint32_t u;
  std::memcpy(&u, &f, 4);
  return u;
}
inline uint32_t ceil_div(uint64_t a, uint64_t b) { return static_cast<uint32_t>((a + b - 1) / b); }

struct Groups {
  uint32_t x = 1, y = 1, z = 1;
};
// A 1-D range of `n` invocations in workgroups of `wg`, folded into x and y when it exceeds
// the device's x limit; shaders index it with linear_id() from include/common.glsl.
Groups groups_1d(const Device& dev, uint64_t n, uint32_t wg);

struct RecorderOptions {
  uint32_t max_dispatches_per_submit = 1024;
  double max_flops_per_submit = 2e11;  // ~0.1 s on a small GPU; far from any watchdog
  // Keep the command buffers after run() so replay() can submit them again: the same
  // dispatches on the same tensors, whose contents may change in between (the next batch).
  // Not profiled (timestamps would need their queries reset per submit).
  bool replayable = false;
};

class Recorder {
 public:
  explicit Recorder(Device& dev, RecorderOptions opts = {});
  ~Recorder();
  Recorder(const Recorder&) = delete;
  Recorder& operator=(const Recorder&) = delete;

  void dispatch(const std::string& shader, const std::vector<Arg>& args, const Push& push, Groups groups,
                const std::vector<uint32_t>& spec = {}, const Cost& cost = {});
  // A buffer-to-buffer copy and a fill, tracked like dispatches.
  void copy(const Tensor& src, const Tensor& dst);
  void fill_zero(const Tensor& dst);

  // Submits what is recorded and waits for all of it; collects profiler events. A replayable
  // recording is closed by it: nothing more can be recorded into it.
  void run();
  // Submits what is recorded so far without waiting; returns a mark for wait(), valid until
  // run(). Recording goes on into a new submit (the hazard state carries over, as at an
  // automatic split).
  size_t flush();
  // Waits until the work recorded before flush() returned mark has finished.
  void wait(size_t mark);
  // Whether it has, without waiting.
  bool finished(size_t mark) const;
  // Submits a replayable recording again, after run(), and waits for it.
  void replay();
  size_t dispatches() const { return total_dispatches_; }
  size_t barriers() const { return total_barriers_; }
  size_t submits() const { return total_submits_; }
  Device& device() const { return dev_; }

 private:
  struct Range { VkBuffer buf; uint64_t lo, hi; };
  struct Label { std::string kernel; Cost cost; };
  struct Chunk {
    VkCommandBuffer cb = VK_NULL_HANDLE;
    VkFence fence = VK_NULL_HANDLE;
    VkQueryPool queries = VK_NULL_HANDLE;
    std::vector<Label> labels;
    bool submitted = false;
  };
  void begin_chunk();
  void submit_chunk();
  void track(const std::vector<Range>& reads, const std::vector<Range>& writes, VkPipelineStageFlags dst_stage);
  void before_command(double flops);
  void after_command(const std::string& kernel, const Cost& cost, bool timed);

  Device& dev_;
  RecorderOptions opts_;
  std::vector<Chunk> chunks_;
  std::vector<Range> written_, read_;
  std::vector<std::shared_ptr<Buffer>> keep_;
  uint32_t chunk_dispatches_ = 0;
  double chunk_flops_ = 0;
  bool profiling_ = false, serialise_ = false, closed_ = false;
  size_t total_dispatches_ = 0, total_barriers_ = 0, total_submits_ = 0;
};

}  // namespace vkdba
