#include "host/runtime/split.h"

#include <algorithm>
#include <numeric>

#include "host/runtime/device.h"
#include "host/runtime/recorder.h"

namespace vkdba {

uint64_t binding_limit(const Device& dev) {
  const DeviceInfo& di = dev.info();
  uint64_t lim = di.max_storage_range;
  if (di.max_texel_elements) lim = std::min<uint64_t>(lim, di.max_texel_elements * 4);
  return lim;
}

int64_t items_per_part(const Device& dev, int64_t n, const std::vector<uint64_t>& bytes_per_item,
                       const std::string& what, const std::vector<uint64_t>& temp_per_item) {
  if (n <= 0) return n;
  const uint64_t lim = binding_limit(dev);
  const DeviceInfo& di = dev.info();
  // Part starts must keep every binding's offset aligned: a multiple of `step` items.
  const uint64_t align = std::max<uint64_t>({16, di.min_storage_align, di.min_texel_align});
  uint64_t fit = static_cast<uint64_t>(n), step = 1;
  auto bound = [&](uint64_t b) {
    if (b == 0) return;
    if (b > lim)
      fail(what, ": one item needs ", b, " bytes in one binding, over the device's limit of ", lim,
           " bytes; it cannot be split further");
    fit = std::min(fit, lim / b);
  };
  for (uint64_t b : bytes_per_item) {
    bound(b);
    if (b) step = std::lcm(step, align / std::gcd(b, align));
  }
  for (uint64_t b : temp_per_item) bound(b);
  if (fit >= static_cast<uint64_t>(n)) return n;
  fit -= fit % step;
  if (fit == 0)
    fail(what, ": parts that fit the device's binding limit of ", lim, " bytes would not start aligned to ", align,
         " bytes");
  return static_cast<int64_t>(fit);
}

Tensor batch_slice(const Tensor& t, int64_t n0, int64_t n) {
  Shape s = t.shape;
  const int64_t per = t.numel() / s.at(0);
  s[0] = n;
  return t.view(n0 * per, s, t.name);
}

Tensor flat_slice(const Tensor& t, int64_t e0, int64_t n) { return t.view(e0, {n}, t.name); }

bool bindable(const Device& dev, const Tensor& t) {
  const DeviceInfo& di = dev.info();
  const uint64_t align = std::max<uint64_t>({16, di.min_storage_align, di.min_texel_align});
  return t.offset % align == 0;
}

Tensor read_slice(Recorder& rec, const Tensor& t, int64_t n0, int64_t n) {
  Tensor v = batch_slice(t, n0, n);
  if (bindable(rec.device(), v)) return v;
  Tensor c = make_tensor(rec.device(), v.shape, t.name + ".part");
  rec.copy(v, c);
  return c;
}

Tensor write_slice(Recorder& rec, const Tensor& t, int64_t n0, int64_t n) {
  Tensor v = batch_slice(t, n0, n);
  return bindable(rec.device(), v) ? v : make_tensor(rec.device(), v.shape, t.name + ".part");
}

void put_slice(Recorder& rec, const Tensor& part, const Tensor& t, int64_t n0, int64_t n) {
  Tensor v = batch_slice(t, n0, n);
  if (part.buf != v.buf || part.offset != v.offset) rec.copy(part, v);
}

}  // namespace vkdba
