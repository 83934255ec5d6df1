#pragma once
// Work over tensors larger than one descriptor binding may span (lavapipe: 128 MiB of storage
// buffer; GPUs: usually 4 GiB). An op whose bindings would be over the limit runs in parts that
// fit: along the batch for batch-parallel ops, in chunks of the flattened range for pointwise
// ones. Each part is an ordinary dispatch on sub-views, so the results are the same as one
// dispatch's, bit for bit, where the op has no reduction across the split.
#include <cstdint>
#include <algorithm>
#include <initializer_list>
#include <string>
#include <vector>

#include "host/common/error.h"
#include "host/runtime/tensor.h"

namespace vkdba {

class Recorder;

// The bytes one binding may span on this device: the storage-buffer range and what an R32F
// texel buffer can address, whichever is less (Device::set_binding_limit lowers both).
uint64_t binding_limit(const Device& dev);

// The number of items per part when `n` items are split so that every binding fits; n when no
// split is needed. bytes_per_item: each sliced binding's bytes per item (part starts stay
// aligned for binding offsets); temp_per_item: temporaries the op makes per part (sized, not
// aligned). Fails naming `what` when a single item is already over the limit.
int64_t items_per_part(const Device& dev, int64_t n, const std::vector<uint64_t>& bytes_per_item,
                       const std::string& what, const std::vector<uint64_t>& temp_per_item = {});

// The dim-0 slice [n0, n0 + n) of t (a view).
Tensor batch_slice(const Tensor& t, int64_t n0, int64_t n);
// Elements [e0, e0 + n) of t, flattened (a view).
Tensor flat_slice(const Tensor& t, int64_t e0, int64_t n);

// Whether a view starting at t's offset may be bound (storage and texel alignment).
bool bindable(const Device& dev, const Tensor& t);
// Slices of small tensors whose items are not a multiple of the binding alignment (the [B,3,3]
// intrinsics, per-image partial sums): the view itself where its start may be bound, else a
// compact copy (read_slice) or a fresh tensor that put_slice copies back into the view.
Tensor read_slice(Recorder& rec, const Tensor& t, int64_t n0, int64_t n);
Tensor write_slice(Recorder& rec, const Tensor& t, int64_t n0, int64_t n);
void put_slice(Recorder& rec, const Tensor& part, const Tensor& t, int64_t n0, int64_t n);

// Runs body(n0, n) over parts of the batch (dim 0 of every tensor in ts, all the same) and
// returns true, or returns false without calling it when everything fits in one dispatch.
template <class F>
bool split_batch(const Device& dev, std::initializer_list<const Tensor*> ts, const std::string& what, F&& body,
                 const std::vector<uint64_t>& temp_per_item = {}) {
  const int64_t N = (*ts.begin())->dim(0);
  std::vector<uint64_t> per;
  for (const Tensor* t : ts) {
    if (!t->defined()) continue;
    if (t->dim(0) != N) fail(what, ": tensor ", t->describe(), " does not share the batch of ", N);
    per.push_back(t->bytes() / static_cast<uint64_t>(N));
  }
  const int64_t step = items_per_part(dev, N, per, what, temp_per_item);
  if (step >= N) return false;
  for (int64_t n0 = 0; n0 < N; n0 += step) body(n0, std::min(step, N - n0));
  return true;
}

// The same over the flattened elements of equally sized tensors (pointwise ops).
template <class F>
bool split_flat(const Device& dev, int64_t numel, const std::string& what, F&& body) {
  const int64_t step = items_per_part(dev, numel, {4}, what);
  if (step >= numel) return false;
  for (int64_t e0 = 0; e0 < numel; e0 += step) body(e0, std::min(step, numel - e0));
  return true;
}

}  // namespace vkdba
