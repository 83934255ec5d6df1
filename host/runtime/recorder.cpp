#include "host/runtime/recorder.h"

#include <algorithm>

#include "host/runtime/device.h"
#include "host/runtime/pipeline.h"
#include "host/runtime/profiler.h"
#include "host/runtime/vk_check.h"

namespace vkdba {

Groups groups_1d(const Device& dev, uint64_t n, uint32_t wg) {
  uint64_t ng = (n + wg - 1) / wg;
  uint64_t maxx = std::min<uint64_t>(dev.info().max_groups[0], 65535);
  if (ng <= maxx) return {static_cast<uint32_t>(std::max<uint64_t>(ng, 1)), 1, 1};
  uint64_t y = (ng + maxx - 1) / maxx;
  if (y > dev.info().max_groups[1]) fail("1-D dispatch of ", n, " invocations exceeds the device's workgroup-count limits");
  return {static_cast<uint32_t>(maxx), static_cast<uint32_t>(y), 1};
}

Recorder::Recorder(Device& dev, RecorderOptions opts) : dev_(dev), opts_(opts) {}

Recorder::~Recorder() {
  // Work still recorded but never run is dropped; work in flight is waited for.
  for (auto& c : chunks_) {
    if (c.submitted) vkWaitForFences(dev_.handle(), 1, &c.fence, VK_TRUE, UINT64_MAX);
    if (c.fence) vkDestroyFence(dev_.handle(), c.fence, nullptr);
    if (c.queries) vkDestroyQueryPool(dev_.handle(), c.queries, nullptr);
    if (c.cb) vkFreeCommandBuffers(dev_.handle(), dev_.command_pool(), 1, &c.cb);
  }
}

void Recorder::begin_chunk() {
  Chunk c;
  VkCommandBufferAllocateInfo ai{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
  ai.commandPool = dev_.command_pool();
  ai.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
  ai.commandBufferCount = 1;
  VK_CHECK(vkAllocateCommandBuffers(dev_.handle(), &ai, &c.cb));
  VkCommandBufferBeginInfo bi{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
  bi.flags = opts_.replayable ? 0 : VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
  VK_CHECK(vkBeginCommandBuffer(c.cb, &bi));
  profiling_ = dev_.profiling() && !opts_.replayable;
  serialise_ = profiling_ && dev_.profile_mode() == ProfileMode::Serial;
  if (profiling_) {
    VkQueryPoolCreateInfo qi{VK_STRUCTURE_TYPE_QUERY_POOL_CREATE_INFO};
    qi.queryType = VK_QUERY_TYPE_TIMESTAMP;
    qi.queryCount = 2 * opts_.max_dispatches_per_submit;
    VK_CHECK(vkCreateQueryPool(dev_.handle(), &qi, nullptr, &c.queries));
    vkCmdResetQueryPool(c.cb, c.queries, 0, qi.queryCount);
  }
  chunks_.push_back(std::move(c));
  chunk_dispatches_ = 0;
  chunk_flops_ = 0;
}

void Recorder::submit_chunk() {
  Chunk& c = chunks_.back();
  VK_CHECK(vkEndCommandBuffer(c.cb));
  VkFenceCreateInfo fci{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
  VK_CHECK(vkCreateFence(dev_.handle(), &fci, nullptr, &c.fence));
  VkSubmitInfo si{VK_STRUCTURE_TYPE_SUBMIT_INFO};
  si.commandBufferCount = 1;
  si.pCommandBuffers = &c.cb;
  VK_CHECK(vkQueueSubmit(dev_.queue(), 1, &si, c.fence));
  c.submitted = true;
  ++total_submits_;
}

void Recorder::before_command(double flops) {
  if (closed_) fail("recorder: a replayable recording takes no more commands once it has run");
  if (chunks_.empty() || chunks_.back().submitted) begin_chunk();
  else if (chunk_dispatches_ >= opts_.max_dispatches_per_submit ||
           (chunk_dispatches_ > 0 && chunk_flops_ + flops > opts_.max_flops_per_submit)) {
    // A barrier at the start of the next submit still orders against this one (same queue).
    submit_chunk();
    begin_chunk();
  }
  chunk_flops_ += flops;
}


void Recorder::track(const std::vector<Range>& reads, const std::vector<Range>& writes, VkPipelineStageFlags) {
  auto hit = [](const std::vector<Range>& set, const Range& r) {
    for (auto& s : set)
      if (s.buf == r.buf && s.lo < r.hi && r.lo < s.hi) return true;
    return false;
  };
  bool need = serialise_ && chunk_dispatches_ > 0;  // serial profiling times each dispatch alone
  for (auto& r : reads) need = need || hit(written_, r);
  for (auto& w : writes) need = need || hit(written_, w) || hit(read_, w);
  if (need) {
    VkMemoryBarrier mb{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
    mb.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT;
    mb.dstAccessMask = VK_ACCESS_SHADER_READ_BIT | VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_READ_BIT |
                       VK_ACCESS_TRANSFER_WRITE_BIT;
    const VkPipelineStageFlags st = VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT;
    vkCmdPipelineBarrier(chunks_.back().cb, st, st, 0, 1, &mb, 0, nullptr, 0, nullptr);
    written_.clear();
    read_.clear();
    ++total_barriers_;
  }
  read_.insert(read_.end(), reads.begin(), reads.end());
  written_.insert(written_.end(), writes.begin(), writes.end());
}

void Recorder::after_command(const std::string& kernel, const Cost& cost, bool) {
  chunks_.back().labels.push_back({kernel, cost});
  ++chunk_dispatches_;
  ++total_dispatches_;
}

void Recorder::dispatch(const std::string& shader, const std::vector<Arg>& args, const Push& push, Groups g,
                        const std::vector<uint32_t>& spec, const Cost& cost) {
  Pipeline& p = dev_.pipelines().get(shader, spec);
  const auto& kinds = p.iface.bindings;
  if (args.size() != kinds.size())
    fail("dispatch of '", shader, "' passes ", args.size(), " bindings but the shader declares ", kinds.size());
  if (push.bytes.size() > kPushBytes)
    fail("dispatch of '", shader, "' pushes ", push.bytes.size(), " bytes; at most ", kPushBytes);
  const DeviceInfo& di = dev_.info();
  if (g.x > di.max_groups[0] || g.y > di.max_groups[1] || g.z > di.max_groups[2])
    fail("dispatch of '", shader, "' with ", g.x, "x", g.y, "x", g.z, " workgroups exceeds the device limit ",
         di.max_groups[0], "x", di.max_groups[1], "x", di.max_groups[2]);
  if (g.x == 0 || g.y == 0 || g.z == 0) return;

  std::vector<Range> reads, writes;
  std::vector<VkDescriptorBufferInfo> binfo(args.size());
  std::vector<VkBufferView> views(args.size());
  std::vector<VkWriteDescriptorSet> wr(args.size());
  for (size_t i = 0; i < args.size(); ++i) {
    const Arg& a = args[i];
    if (!a.t.defined()) fail("dispatch of '", shader, "': binding ", i, " is an undefined tensor");
    const uint64_t bytes = std::max<uint64_t>(a.t.bytes(), 4);
    if (a.t.offset + bytes > a.t.buf->size() && a.t.bytes() > 0)
      fail("dispatch of '", shader, "': tensor ", a.t.describe(), " runs past the end of its buffer");
    wr[i] = {VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET};
    wr[i].dstBinding = static_cast<uint32_t>(i);
    wr[i].descriptorCount = 1;
    const bool texel_binding = kinds[i] == BindingKind::UniformTexel || kinds[i] == BindingKind::StorageTexel;
    if (texel_binding != (a.texel != TexelFormat::None))
      fail("dispatch of '", shader, "': binding ", i, " (tensor ", a.t.describe(), ") is a ",
           binding_kind_name(kinds[i]), " in the shader but was passed as a ",
           a.texel == TexelFormat::None ? "storage buffer" : "texel buffer");
    if (texel_binding) {
      const uint64_t comps = a.texel == TexelFormat::RGBA32F ? 4 : 1;
      if (a.t.numel() % comps) fail("dispatch of '", shader, "': tensor ", a.t.describe(), " is bound as vec4 texels but has ", a.t.numel(), " elements");
      if (static_cast<uint64_t>(a.t.numel()) / comps > di.max_texel_elements)
        fail("tensor ", a.t.describe(), " has ", a.t.numel() / comps, " texels, over the device's texel-buffer limit of ",
             di.max_texel_elements, " (shader '", shader, "'); the op must split it");
      if (di.min_texel_align && a.t.offset % di.min_texel_align)
        fail("tensor ", a.t.describe(), " starts at byte ", a.t.offset, ", not aligned to ", di.min_texel_align, " for a texel buffer");
      views[i] = a.t.buf->texel_view(a.t.offset, bytes,
                                     a.texel == TexelFormat::RGBA32F ? VK_FORMAT_R32G32B32A32_SFLOAT : VK_FORMAT_R32_SFLOAT);
      wr[i].descriptorType = kinds[i] == BindingKind::UniformTexel ? VK_DESCRIPTOR_TYPE_UNIFORM_TEXEL_BUFFER
                                                                    : VK_DESCRIPTOR_TYPE_STORAGE_TEXEL_BUFFER;
      wr[i].pTexelBufferView = &views[i];
    } else {
      if (bytes > di.max_storage_range)
        fail("tensor ", a.t.describe(), " is ", bytes, " bytes, over the device's storage-buffer binding limit of ",
             di.max_storage_range, " bytes (shader '", shader, "'); the op must split it");
      if (di.min_storage_align && a.t.offset % di.min_storage_align)
        fail("tensor ", a.t.describe(), " starts at byte ", a.t.offset, ", not aligned to ", di.min_storage_align,
             " for a storage buffer (shader '", shader, "')");
      binfo[i] = {a.t.buf->handle(), a.t.offset, bytes};
      wr[i].descriptorType = kinds[i] == BindingKind::UniformBuffer ? VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER
                                                                     : VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
      wr[i].pBufferInfo = &binfo[i];
    }
    Range r{a.t.buf->handle(), a.t.offset, a.t.offset + bytes};
    if (a.access != Access::Write) reads.push_back(r);
    if (a.access != Access::Read) writes.push_back(r);
    keep_.push_back(a.t.buf);
  }

  before_command(cost.flops);
  VkCommandBuffer cb = chunks_.back().cb;
  track(reads, writes, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT);
  vkCmdBindPipeline(cb, VK_PIPELINE_BIND_POINT_COMPUTE, p.pipeline);
  if (!wr.empty())
    dev_.push_descriptor(cb, VK_PIPELINE_BIND_POINT_COMPUTE, p.layout, 0, static_cast<uint32_t>(wr.size()), wr.data());
  if (!push.bytes.empty())
    vkCmdPushConstants(cb, p.layout, VK_SHADER_STAGE_COMPUTE_BIT, 0, static_cast<uint32_t>(push.bytes.size()),
                       push.bytes.data());
  Chunk& c = chunks_.back();
  if (profiling_) vkCmdWriteTimestamp(cb, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT, c.queries, 2 * chunk_dispatches_);
  vkCmdDispatch(cb, g.x, g.y, g.z);
  if (profiling_) vkCmdWriteTimestamp(cb, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT, c.queries, 2 * chunk_dispatches_ + 1);
  after_command(shader, cost, profiling_);
}

void Recorder::copy(const Tensor& src, const Tensor& dst) {
  if (src.numel() != dst.numel()) fail("copy from ", src.describe(), " to ", dst.describe(), ": sizes differ");
  if (src.numel() == 0) return;
  before_command(0);
  track({{src.buf->handle(), src.offset, src.offset + src.bytes()}}, {{dst.buf->handle(), dst.offset, dst.offset + dst.bytes()}},
        VK_PIPELINE_STAGE_TRANSFER_BIT);
  Chunk& c = chunks_.back();
  if (profiling_) vkCmdWriteTimestamp(c.cb, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT, c.queries, 2 * chunk_dispatches_);
  VkBufferCopy bc{src.offset, dst.offset, src.bytes()};
  vkCmdCopyBuffer(c.cb, src.buf->handle(), dst.buf->handle(), 1, &bc);
  if (profiling_) vkCmdWriteTimestamp(c.cb, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT, c.queries, 2 * chunk_dispatches_ + 1);
  keep_.push_back(src.buf);
  keep_.push_back(dst.buf);
  after_command("copy_buffer", {0, 2.0 * src.bytes(), shape_text(src.shape)}, profiling_);
}

void Recorder::fill_zero(const Tensor& dst) {
  if (dst.numel() == 0) return;
  before_command(0);
  track({}, {{dst.buf->handle(), dst.offset, dst.offset + dst.bytes()}}, VK_PIPELINE_STAGE_TRANSFER_BIT);
  Chunk& c = chunks_.back();
  if (profiling_) vkCmdWriteTimestamp(c.cb, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT, c.queries, 2 * chunk_dispatches_);
  vkCmdFillBuffer(c.cb, dst.buf->handle(), dst.offset, dst.bytes(), 0);
  if (profiling_) vkCmdWriteTimestamp(c.cb, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT, c.queries, 2 * chunk_dispatches_ + 1);
  keep_.push_back(dst.buf);
  after_command("fill_buffer", {0, 1.0 * dst.bytes(), shape_text(dst.shape)}, profiling_);
}

size_t Recorder::flush() {
  if (!chunks_.empty() && !chunks_.back().submitted) submit_chunk();
  return chunks_.size();
}

void Recorder::wait(size_t mark) {
  for (size_t ci = 0; ci < mark && ci < chunks_.size(); ++ci) {
    VkResult r = vkWaitForFences(dev_.handle(), 1, &chunks_[ci].fence, VK_TRUE, UINT64_MAX);
    if (r != VK_SUCCESS) vk_fail(r, "waiting for a submit", __FILE__, __LINE__);
  }
}

bool Recorder::finished(size_t mark) const {
  // A fence's signal covers every earlier submit on the queue: the last one says for all.
  if (mark == 0 || mark > chunks_.size()) return mark == 0;
  const Chunk& c = chunks_[mark - 1];
  return c.submitted && vkGetFenceStatus(dev_.handle(), c.fence) == VK_SUCCESS;
}

void Recorder::run() {
  if (!chunks_.empty() && !chunks_.back().submitted) submit_chunk();
  std::vector<ProfileEvent> events;
  uint64_t base = UINT64_MAX;
  std::vector<std::vector<uint64_t>> stamps(chunks_.size());
  for (size_t ci = 0; ci < chunks_.size(); ++ci) {
    Chunk& c = chunks_[ci];
    VkResult r = vkWaitForFences(dev_.handle(), 1, &c.fence, VK_TRUE, UINT64_MAX);
    if (r != VK_SUCCESS) vk_fail(r, "waiting for a submit", __FILE__, __LINE__);
    if (c.queries && !c.labels.empty()) {
      stamps[ci].resize(2 * c.labels.size());
      VK_CHECK(vkGetQueryPoolResults(dev_.handle(), c.queries, 0, static_cast<uint32_t>(stamps[ci].size()),
                                     stamps[ci].size() * 8, stamps[ci].data(), 8,
                                     VK_QUERY_RESULT_64_BIT | VK_QUERY_RESULT_WAIT_BIT));
      base = std::min(base, stamps[ci][0]);
    }
  }
  if (base != UINT64_MAX) {
    Profiler& prof = dev_.profiler();
    double offset = 0;
    for (auto& e : prof.events()) offset = std::max(offset, e.start_us + e.dur_us);
    const double ns = dev_.info().timestamp_period_ns;
    const bool bracket = dev_.profile_mode() == ProfileMode::Bracket;
    uint64_t prev_end = base;  // bracket: the queue's completion so far (chunks run in order)
    for (size_t ci = 0; ci < chunks_.size(); ++ci)
      for (size_t i = 0; i < chunks_[ci].labels.size() && !stamps[ci].empty(); ++i) {
        auto& l = chunks_[ci].labels[i];
        uint64_t t0 = stamps[ci][2 * i], t1 = stamps[ci][2 * i + 1];
        if (bracket) {
          // A top-of-pipe stamp is taken as soon as the dispatch is reached, possibly long
          // before the work ahead of it ends: its own time starts when both have happened.
          t0 = std::max(t0, prev_end);
          t1 = std::max(t1, t0);
          prev_end = t1;
        }
        ProfileEvent e{l.kernel, l.cost.shape, l.cost.flops, l.cost.bytes, offset + (t0 - base) * ns / 1000.0,
                       (t1 - t0) * ns / 1000.0};
        prof.add(std::move(e));
      }
  }
  if (opts_.replayable) {
    closed_ = true;  // the command buffers and the buffers they use stay for replay()
    return;
  }
  for (auto& c : chunks_) {
    vkDestroyFence(dev_.handle(), c.fence, nullptr);
    if (c.queries) vkDestroyQueryPool(dev_.handle(), c.queries, nullptr);
    vkFreeCommandBuffers(dev_.handle(), dev_.command_pool(), 1, &c.cb);
  }
  chunks_.clear();
  written_.clear();
  read_.clear();
  keep_.clear();
}

void Recorder::replay() {
  if (!closed_) fail("recorder: replay() needs a replayable recording that has run");
  for (auto& c : chunks_) {
    VK_CHECK(vkResetFences(dev_.handle(), 1, &c.fence));
    VkSubmitInfo si{VK_STRUCTURE_TYPE_SUBMIT_INFO};
    si.commandBufferCount = 1;
    si.pCommandBuffers = &c.cb;
    VK_CHECK(vkQueueSubmit(dev_.queue(), 1, &si, c.fence));
    ++total_submits_;
  }
  for (auto& c : chunks_) {
    const VkResult r = vkWaitForFences(dev_.handle(), 1, &c.fence, VK_TRUE, UINT64_MAX);
    if (r != VK_SUCCESS) vk_fail(r, "waiting for a replayed submit", __FILE__, __LINE__);
  }
}

}  // namespace vkdba
