#include "kernels/maxpool.h"

namespace vkdba::ops {

Shape maxpool_output_shape(const Shape& x, const MaxPoolParams& p) {
  if (x.size() != 4) fail("maxpool: input must be [N,C,H,W], got ", shape_text(x));
  if (p.pad * 2 > p.kernel) fail("maxpool: padding ", p.pad, " exceeds half the kernel ", p.kernel);
  int64_t oh = (x[2] + 2 * p.pad - p.kernel) / p.stride + 1, ow = (x[3] + 2 * p.pad - p.kernel) / p.stride + 1;
  if (oh < 1 || ow < 1) fail("maxpool: input ", shape_text(x), " is smaller than the window");
  return {x[0], x[1], oh, ow};
}

static void check(const char* what, const Tensor& t, const Shape& s) {
  if (t.shape != s) fail("maxpool: ", what, " tensor ", t.describe(), " should be ", shape_text(s));
}

void maxpool_forward(Recorder& rec, const Tensor& x, const Tensor& y, const Tensor& argmax, const MaxPoolParams& p) {
  Shape os = maxpool_output_shape(x.shape, p);
  check("output", y, os);
  check("argmax", argmax, os);
  if (x.dim(2) * x.dim(3) >= (1 << 24)) fail("maxpool: plane of ", x.describe(), " too large for float indices");
  if (split_batch(rec.device(), {&x, &y, &argmax}, "maxpool " + x.describe(), [&](int64_t n0, int64_t n) {
        maxpool_forward(rec, batch_slice(x, n0, n), batch_slice(y, n0, n), batch_slice(argmax, n0, n), p);
      }))
    return;
  struct { int NC, H, W, OH, OW; } pc{int(x.dim(0) * x.dim(1)), int(x.dim(2)), int(x.dim(3)), int(os[2]), int(os[3])};
  rec.dispatch("maxpool_fwd", {texel(x), out(y), out(argmax)}, pc, groups_1d(rec.device(), y.numel(), 256),
               {uint32_t(p.kernel), uint32_t(p.stride), uint32_t(p.pad)},
               {double(p.kernel * p.kernel) * y.numel(), 4.0 * (x.numel() + 2 * y.numel()), shape_text(x.shape)});
}

void maxpool_backward(Recorder& rec, const Tensor& dy, const Tensor& argmax, const Tensor& dx, const MaxPoolParams& p) {
  Shape os = maxpool_output_shape(dx.shape, p);
  check("output gradient", dy, os);
  check("argmax", argmax, os);
  if (split_batch(rec.device(), {&dy, &argmax, &dx}, "maxpool backward " + dx.describe(), [&](int64_t n0, int64_t n) {
        maxpool_backward(rec, batch_slice(dy, n0, n), batch_slice(argmax, n0, n), batch_slice(dx, n0, n), p);
      }))
    return;
  struct { int NC, H, W, OH, OW; } pc{int(dx.dim(0) * dx.dim(1)), int(dx.dim(2)), int(dx.dim(3)), int(os[2]), int(os[3])};
  rec.dispatch("maxpool_bwd", {texel(dy), texel(argmax), inout(dx)}, pc, groups_1d(rec.device(), dx.numel(), 256),
               {uint32_t(p.kernel), uint32_t(p.stride), uint32_t(p.pad)},
               {double(dx.numel()), 4.0 * (2 * dx.numel() + 2 * dy.numel()), shape_text(dx.shape)});
}

}  // namespace vkdba::ops
