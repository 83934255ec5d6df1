#include "kernels/concat.h"

namespace vkdba::ops {

void copy_channels(Recorder& rec, const Tensor& src, int src_c0, const Tensor& dst, int dst_c0, int count,
                   bool accumulate) {
  if (src.rank() != 4 || dst.rank() != 4 || src.dim(0) != dst.dim(0) || src.dim(2) != dst.dim(2) ||
      src.dim(3) != dst.dim(3))
    fail("concat: tensors ", src.describe(), " and ", dst.describe(), " must be [N,C,H,W] with the same N, H, W");
  if (count < 0 || src_c0 < 0 || dst_c0 < 0 || src_c0 + count > src.dim(1) || dst_c0 + count > dst.dim(1))
    fail("concat: channels [", src_c0, ", ", src_c0 + count, ") of ", src.describe(), " to [", dst_c0, ", ",
         dst_c0 + count, ") of ", dst.describe(), " are out of range");
  if (count == 0) return;
  if (split_batch(rec.device(), {&src, &dst}, "concat " + src.describe() + " -> " + dst.describe(),
                  [&](int64_t n0, int64_t n) {
                    copy_channels(rec, batch_slice(src, n0, n), src_c0, batch_slice(dst, n0, n), dst_c0, count,
                                  accumulate);
                  }))
    return;
  const int HW = int(src.dim(2) * src.dim(3));
  struct { int N, count, HW, src_C, src_c0, dst_C, dst_c0; } pc{int(src.dim(0)), count, HW, int(src.dim(1)), src_c0,
                                                                int(dst.dim(1)), dst_c0};
  const uint64_t n = uint64_t(src.dim(0)) * count * HW;
  rec.dispatch("concat", {texel(src), accumulate ? inout(dst) : out(dst)}, pc, groups_1d(rec.device(), n, 256),
               {accumulate ? 1u : 0u}, {accumulate ? double(n) : 0.0, (accumulate ? 12.0 : 8.0) * n,
                shape_text(src.shape) + "->" + shape_text(dst.shape)});
}

void concat_forward(Recorder& rec, const std::vector<Tensor>& inputs, const Tensor& y) {
  int c0 = 0;
  for (const Tensor& t : inputs) {
    copy_channels(rec, t, 0, y, c0, int(t.dim(1)), false);
    c0 += int(t.dim(1));
  }
  if (c0 != y.dim(1)) fail("concat: inputs have ", c0, " channels in all but the output ", y.describe(), " has ", y.dim(1));
}

void concat_backward(Recorder& rec, const Tensor& dy, const std::vector<Tensor>& grads) {
  int c0 = 0;
  for (const Tensor& g : grads) {
    if (!g.defined()) fail("concat backward: every input gradient must be given (its channel count places the next)");
    copy_channels(rec, dy, c0, g, 0, int(g.dim(1)), true);
    c0 += int(g.dim(1));
  }
  if (c0 != dy.dim(1)) fail("concat backward: gradients have ", c0, " channels but ", dy.describe(), " has ", dy.dim(1));
}

void split_forward(Recorder& rec, const Tensor& x, const std::vector<Tensor>& outputs) {
  int c0 = 0;
  for (const Tensor& t : outputs) {
    copy_channels(rec, x, c0, t, 0, int(t.dim(1)), false);
    c0 += int(t.dim(1));
  }
  if (c0 != x.dim(1)) fail("split: outputs have ", c0, " channels in all but the input ", x.describe(), " has ", x.dim(1));
}

}  // namespace vkdba::ops
