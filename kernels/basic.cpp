#include "kernels/basic.h"

#include <algorithm>

namespace vkdba::ops {

static void same_size(const char* op, const Tensor& a, const Tensor& b) {
  if (a.numel() != b.numel()) fail(op, ": tensor ", a.describe(), " and tensor ", b.describe(), " differ in size");
}

void fill(Recorder& rec, const Tensor& dst, float value) {
  if (split_flat(rec.device(), dst.numel(), "fill " + dst.describe(),
                 [&](int64_t e0, int64_t k) { fill(rec, flat_slice(dst, e0, k), value); }))
    return;
  struct { uint32_t n; float v; } p{static_cast<uint32_t>(dst.numel()), value};
  rec.dispatch("fill", {out(dst)}, p, groups_1d(rec.device(), dst.numel(), 256), {},
               {0, 4.0 * dst.numel(), shape_text(dst.shape)});
}

void copy(Recorder& rec, const Tensor& src, const Tensor& dst) {
  same_size("copy", src, dst);
  if (split_flat(rec.device(), src.numel(), "copy " + src.describe() + " -> " + dst.describe(),
                 [&](int64_t e0, int64_t k) { copy(rec, flat_slice(src, e0, k), flat_slice(dst, e0, k)); }))
    return;
  const int64_t n = src.numel(), n4 = n / 4, body = 4 * n4;
  const uint64_t talign = std::max<uint64_t>(rec.device().info().min_texel_align, 16);
  int64_t done = 0;
  if (n4 > 0 && src.offset % talign == 0 && dst.offset % 16 == 0) {
    rec.dispatch("copy_vec4", {texel4(src.view(0, {body})), out(dst.view(0, {body}))}, static_cast<uint32_t>(n4),
                 groups_1d(rec.device(), n4, 256), {}, {0, 8.0 * body, shape_text(src.shape)});
    done = body;
  }
  if (done < n) {
    Tensor s = src.view(done, {n - done}), d = dst.view(done, {n - done});
    rec.dispatch("copy", {texel(s), out(d)}, static_cast<uint32_t>(n - done), groups_1d(rec.device(), n - done, 256),
                 {}, {0, 8.0 * (n - done), shape_text(src.shape)});
  }
}

static void eltwise(Recorder& rec, uint32_t op, const Tensor& x, const Tensor& y, const Tensor& z, float a, float b) {
  if (split_flat(rec.device(), z.numel(), "eltwise " + z.describe(), [&](int64_t e0, int64_t k) {
        eltwise(rec, op, flat_slice(x, e0, k), flat_slice(y, e0, k), flat_slice(z, e0, k), a, b);
      }))
    return;
  struct { uint32_t n; float a, b; } p{static_cast<uint32_t>(z.numel()), a, b};
  // An in-place op binds the same range as input and output; the recorder tracks both.
  rec.dispatch("eltwise", {texel(x), texel(y), out(z)}, p, groups_1d(rec.device(), (z.numel() + 3) / 4, 256), {op},
               {2.0 * z.numel(), 12.0 * z.numel(), shape_text(z.shape)});
}

void axpby(Recorder& rec, float a, const Tensor& x, float b, const Tensor& y, const Tensor& z) {
  same_size("axpby", x, y);
  same_size("axpby", x, z);
  eltwise(rec, 0, x, y, z, a, b);
}

void mul(Recorder& rec, const Tensor& x, const Tensor& y, const Tensor& z) {
  same_size("mul", x, y);
  same_size("mul", x, z);
  eltwise(rec, 1, x, y, z, 0, 0);
}

void scale_shift(Recorder& rec, const Tensor& x, float a, float b, const Tensor& z) {
  same_size("scale_shift", x, z);
  eltwise(rec, 2, x, x, z, a, b);
}

static constexpr int64_t kPerGroup = 4096;

int64_t reduce_scratch_elems(int64_t n) { return std::max<int64_t>(1, (n + kPerGroup - 1) / kPerGroup); }

void reduce(Recorder& rec, const Tensor& x, const Tensor& result, ReduceOp op, Tensor scratch) {
  const int64_t n = x.numel();
  if (n == 0) fail("reduce of the empty tensor ", x.describe());
  if (result.numel() < 1) fail("reduce: output tensor ", result.describe(), " is empty");
  const int64_t groups = reduce_scratch_elems(n);
  if (!scratch.defined()) scratch = make_tensor(rec.device(), {groups}, "reduce.scratch");
  if (scratch.numel() < groups) fail("reduce: scratch tensor ", scratch.describe(), " needs ", groups, " elements");
  const uint32_t kind = op == ReduceOp::Max ? 1 : 0;
  const float scale = op == ReduceOp::Mean ? 1.0f / static_cast<float>(n) : 1.0f;
  struct { uint32_t n, per_group; float scale; } p1{static_cast<uint32_t>(n), static_cast<uint32_t>(kPerGroup), 1.0f};
  // Pass 1 scales nothing; pass 2 applies 1/n once, to the total.
  Tensor partial = scratch.view(0, {groups});
  rec.dispatch("reduce", {texel(x), out(partial)}, p1, {static_cast<uint32_t>(groups), 1, 1}, {kind},
               {static_cast<double>(n), 4.0 * n, shape_text(x.shape)});
  struct { uint32_t n, per_group; float scale; } p2{static_cast<uint32_t>(groups), static_cast<uint32_t>(groups), scale};
  rec.dispatch("reduce", {texel(partial), out(result.view(0, {1}))}, p2, {1, 1, 1}, {kind},
               {static_cast<double>(groups), 4.0 * groups, "partials"});
}

}  // namespace vkdba::ops
