#pragma once
// Device buffers and fp32 tensors. A Tensor is a view (buffer, byte offset, shape, name) so
// sub-views and arena slices cost nothing; the buffer lives while any view or recorded
// dispatch holds it.
#include <vulkan/vulkan.h>

#include <cstdint>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <tuple>
#include <vector>

namespace vkdba {

class Device;
using Shape = std::vector<int64_t>;
std::string shape_text(const Shape& s);
int64_t shape_numel(const Shape& s);

class Buffer {
 public:
  Buffer(Device& dev, uint64_t bytes, std::string name);
  ~Buffer();
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;
  VkBuffer handle() const { return buf_; }
  uint64_t size() const { return size_; }
  const std::string& name() const { return name_; }
  void* mapped() const { return mapped_; }  // null when the memory is not host-visible
  Device& device() const { return dev_; }
  // Texel-buffer views are made on first use and kept with the buffer.
  VkBufferView texel_view(uint64_t offset, uint64_t range, VkFormat fmt);

 private:
  Device& dev_;
  VkBuffer buf_ = VK_NULL_HANDLE;
  VkDeviceMemory mem_ = VK_NULL_HANDLE;
  void* mapped_ = nullptr;
  uint64_t size_, alloc_bytes_ = 0;
  std::string name_;
  std::map<std::tuple<uint64_t, uint64_t, int>, VkBufferView> views_;
};

struct Tensor {
  std::shared_ptr<Buffer> buf;
  uint64_t offset = 0;  // bytes into buf
  Shape shape;
  std::string name;

  bool defined() const { return buf != nullptr; }
  int64_t numel() const { return shape_numel(shape); }
  uint64_t bytes() const { return static_cast<uint64_t>(numel()) * 4; }
  int64_t dim(int i) const { return shape.at(i < 0 ? shape.size() + i : static_cast<size_t>(i)); }
  int rank() const { return static_cast<int>(shape.size()); }
  // A view of numel(shape) elements starting elem_offset elements in.
  Tensor view(int64_t elem_offset, const Shape& shape, const std::string& name = "") const;
  Tensor reshape(const Shape& shape) const;
  // Synchronous copies; the caller has finished (waited for) any work that writes the tensor.
  void upload(std::span<const float> data) const;
  std::vector<float> download() const;
  std::string describe() const;  // "name [shape]"
};

// A new zero-filled tensor in its own buffer.
Tensor make_tensor(Device& dev, const Shape& shape, const std::string& name);
Tensor make_tensor(Device& dev, const Shape& shape, const std::string& name, std::span<const float> data);

// Bump allocator over one large buffer for per-step temporaries: alloc() is free, reset()
// frees everything at once. Grows by adding blocks when full.
class Arena {
 public:
  Arena(Device& dev, uint64_t block_bytes, std::string name = "arena");
  Tensor alloc(const Shape& shape, const std::string& name);
  void reset();
  uint64_t used() const;
  uint64_t peak() const { return peak_; }
  uint64_t capacity() const;

 private:
  Device& dev_;
  uint64_t block_bytes_, peak_ = 0;
  std::string name_;
  std::vector<std::shared_ptr<Buffer>> blocks_;
  std::vector<uint64_t> used_;
  size_t current_ = 0;
};

}  // namespace vkdba
