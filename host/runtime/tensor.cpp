#include "host/runtime/tensor.h"

#include <algorithm>
#include <cstring>

#include "host/runtime/device.h"
#include "host/runtime/vk_check.h"

namespace vkdba {

std::string shape_text(const Shape& s) {
  std::string t = "[";
  for (size_t i = 0; i < s.size(); ++i) t += (i ? "," : "") + std::to_string(s[i]);
  return t + "]";
}

int64_t shape_numel(const Shape& s) {
  int64_t n = 1;
  for (auto d : s) n *= d;
  return n;
}

Buffer::Buffer(Device& dev, uint64_t bytes, std::string name) : dev_(dev), size_(std::max<uint64_t>(bytes, 16)), name_(std::move(name)) {
  if (size_ > dev.info().max_alloc && dev.info().max_alloc)
    fail("tensor '", name_, "' needs ", size_, " bytes, over the device's single-allocation limit of ",
         dev.info().max_alloc, " bytes");
  VkBufferCreateInfo bci{VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
  bci.size = size_;
  bci.usage = VK_BUFFER_USAGE_STORAGE_BUFFER_BIT | VK_BUFFER_USAGE_UNIFORM_TEXEL_BUFFER_BIT |
              VK_BUFFER_USAGE_STORAGE_TEXEL_BUFFER_BIT | VK_BUFFER_USAGE_TRANSFER_SRC_BIT |
              VK_BUFFER_USAGE_TRANSFER_DST_BIT;
  bci.sharingMode = VK_SHARING_MODE_EXCLUSIVE;
  VK_CHECK(vkCreateBuffer(dev.handle(), &bci, nullptr, &buf_));
  VkMemoryRequirements req;
  vkGetBufferMemoryRequirements(dev.handle(), buf_, &req);
  uint32_t type = UINT32_MAX;
  if (dev.tensors_host_visible())
    type = dev.memory_type(req.memoryTypeBits, VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT);
  if (type == UINT32_MAX) type = dev.memory_type(req.memoryTypeBits, VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT);
  if (type == UINT32_MAX) type = dev.memory_type(req.memoryTypeBits, 0);
  VkMemoryAllocateInfo mai{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
  mai.allocationSize = req.size;
  mai.memoryTypeIndex = type;
  VkResult r = vkAllocateMemory(dev.handle(), &mai, nullptr, &mem_);
  if (r != VK_SUCCESS) {
    vkDestroyBuffer(dev.handle(), buf_, nullptr);
    fail("out of device memory allocating tensor '", name_, "' (", req.size, " bytes; ",
         dev.bytes_allocated(), " bytes already allocated): ", vk_result_name(r));
  }
  VK_CHECK(vkBindBufferMemory(dev.handle(), buf_, mem_, 0));
  if (dev.tensors_host_visible()) VK_CHECK(vkMapMemory(dev.handle(), mem_, 0, VK_WHOLE_SIZE, 0, &mapped_));
  if (mapped_) std::memset(mapped_, 0, size_);
  else dev.run_now([&](VkCommandBuffer cb) { vkCmdFillBuffer(cb, buf_, 0, VK_WHOLE_SIZE, 0); });
  alloc_bytes_ = req.size;
  dev.note_alloc(static_cast<int64_t>(alloc_bytes_));
  size_ = bytes;
}

Buffer::~Buffer() {
  for (auto& [k, v] : views_) vkDestroyBufferView(dev_.handle(), v, nullptr);
  vkDestroyBuffer(dev_.handle(), buf_, nullptr);
  if (mapped_) vkUnmapMemory(dev_.handle(), mem_);
  vkFreeMemory(dev_.handle(), mem_, nullptr);
  dev_.note_alloc(-static_cast<int64_t>(alloc_bytes_));
}

VkBufferView Buffer::texel_view(uint64_t offset, uint64_t range, VkFormat fmt) {
  auto key = std::make_tuple(offset, range, static_cast<int>(fmt));
  auto it = views_.find(key);
  if (it != views_.end()) return it->second;
  VkBufferViewCreateInfo vci{VK_STRUCTURE_TYPE_BUFFER_VIEW_CREATE_INFO};
  vci.buffer = buf_;
  vci.format = fmt;
  vci.offset = offset;
  vci.range = range;
  VkBufferView v;
  VK_CHECK(vkCreateBufferView(dev_.handle(), &vci, nullptr, &v));
  views_[key] = v;
  return v;
}

Tensor Tensor::view(int64_t elem_offset, const Shape& s, const std::string& n) const {
  if (elem_offset < 0 || elem_offset + shape_numel(s) > numel())
    fail("view of ", shape_text(s), " at element ", elem_offset, " does not fit in tensor ", describe());
  return Tensor{buf, offset + static_cast<uint64_t>(elem_offset) * 4, s, n.empty() ? name : n};
}

Tensor Tensor::reshape(const Shape& s) const {
  if (shape_numel(s) != numel()) fail("cannot reshape ", describe(), " to ", shape_text(s));
  return Tensor{buf, offset, s, name};
}

std::string Tensor::describe() const { return "'" + name + "' " + shape_text(shape); }

// Staging path for device-local memory: a host-visible buffer and a copy command.
namespace {
struct Staging {
  Device& dev;
  VkBuffer buf = VK_NULL_HANDLE;
  VkDeviceMemory mem = VK_NULL_HANDLE;
  void* ptr = nullptr;
  Staging(Device& d, uint64_t bytes) : dev(d) {
    VkBufferCreateInfo bci{VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
    bci.size = std::max<uint64_t>(bytes, 4);
    bci.usage = VK_BUFFER_USAGE_TRANSFER_SRC_BIT | VK_BUFFER_USAGE_TRANSFER_DST_BIT;
    VK_CHECK(vkCreateBuffer(dev.handle(), &bci, nullptr, &buf));
    VkMemoryRequirements req;
    vkGetBufferMemoryRequirements(dev.handle(), buf, &req);
    VkMemoryAllocateInfo mai{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
    mai.allocationSize = req.size;
    mai.memoryTypeIndex = dev.memory_type(req.memoryTypeBits, VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT);
    VK_CHECK(vkAllocateMemory(dev.handle(), &mai, nullptr, &mem));
    VK_CHECK(vkBindBufferMemory(dev.handle(), buf, mem, 0));
    VK_CHECK(vkMapMemory(dev.handle(), mem, 0, VK_WHOLE_SIZE, 0, &ptr));
  }
  ~Staging() {
    vkUnmapMemory(dev.handle(), mem);
    vkDestroyBuffer(dev.handle(), buf, nullptr);
    vkFreeMemory(dev.handle(), mem, nullptr);
  }
  void copy(VkBuffer dst, uint64_t dst_off, VkBuffer src, uint64_t src_off, uint64_t bytes) {
    dev.run_now([&](VkCommandBuffer cb) {
      VkBufferCopy c{src_off, dst_off, bytes};
      vkCmdCopyBuffer(cb, src, dst, 1, &c);
    });
  }
};
}  // namespace

void Tensor::upload(std::span<const float> data) const {
  if (static_cast<int64_t>(data.size()) != numel())
    fail("upload of ", data.size(), " values into tensor ", describe(), " of ", numel(), " elements");
  if (buf->mapped()) {
    std::memcpy(static_cast<char*>(buf->mapped()) + offset, data.data(), bytes());
    return;
  }
  Staging st(buf->device(), bytes());
  std::memcpy(st.ptr, data.data(), bytes());
  st.copy(buf->handle(), offset, st.buf, 0, bytes());
}

std::vector<float> Tensor::download() const {
  std::vector<float> out(static_cast<size_t>(numel()));
  if (buf->mapped()) {
    std::memcpy(out.data(), static_cast<const char*>(buf->mapped()) + offset, bytes());
    return out;
  }
  Staging st(buf->device(), bytes());
  st.copy(st.buf, 0, buf->handle(), offset, bytes());
  std::memcpy(out.data(), st.ptr, bytes());
  return out;
}

Tensor make_tensor(Device& dev, const Shape& shape, const std::string& name) {
  for (auto d : shape)
    if (d < 0) fail("tensor '", name, "' has a negative dimension: ", shape_text(shape));
  auto b = std::make_shared<Buffer>(dev, static_cast<uint64_t>(shape_numel(shape)) * 4, name);
  return Tensor{b, 0, shape, name};
}

Tensor make_tensor(Device& dev, const Shape& shape, const std::string& name, std::span<const float> data) {
  Tensor t = make_tensor(dev, shape, name);
  t.upload(data);
  return t;
}

Arena::Arena(Device& dev, uint64_t block_bytes, std::string name) : dev_(dev), block_bytes_(block_bytes), name_(std::move(name)) {}

Tensor Arena::alloc(const Shape& shape, const std::string& name) {
  const uint64_t align = 256;  // covers storage and texel offset alignment on every device we know
  uint64_t bytes = static_cast<uint64_t>(shape_numel(shape)) * 4;
  while (true) {
    if (current_ < blocks_.size()) {
      uint64_t off = (used_[current_] + align - 1) / align * align;
      if (off + bytes <= blocks_[current_]->size()) {
        used_[current_] = off + bytes;
        peak_ = std::max(peak_, used());
        return Tensor{blocks_[current_], off, shape, name};
      }
      ++current_;
      continue;
    }
    uint64_t sz = std::max(block_bytes_, bytes);
    blocks_.push_back(std::make_shared<Buffer>(dev_, sz, name_ + ".block" + std::to_string(blocks_.size())));
    used_.push_back(0);
  }
}

void Arena::reset() {
  std::fill(used_.begin(), used_.end(), 0);
  current_ = 0;
}

uint64_t Arena::used() const {
  uint64_t u = 0;
  for (auto x : used_) u += x;
  return u;
}

uint64_t Arena::capacity() const {
  uint64_t c = 0;
  for (auto& b : blocks_) c += b->size();
  return c;
}

}  // namespace vkdba
