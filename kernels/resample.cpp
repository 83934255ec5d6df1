#include "kernels/resample.h"

#include "kernels/avgpool.h"

namespace vkdba::ops {

namespace {
struct Dims { int NC, H, W, OH, OW; };
Dims dims(const Tensor& x, const Tensor& y) {
  if (x.rank() != 4 || y.rank() != 4 || x.dim(0) != y.dim(0) || x.dim(1) != y.dim(1))
    fail("resample: tensors ", x.describe(), " and ", y.describe(), " must be [N,C,H,W] with the same N and C");
  return {int(x.dim(0) * x.dim(1)), int(x.dim(2)), int(x.dim(3)), int(y.dim(2)), int(y.dim(3))};
}
const char* name(Resample m) { return m == Resample::Nearest ? "nearest " : "bilinear "; }
}  // namespace

void resample_forward(Recorder& rec, Resample mode, const Tensor& x, const Tensor& y) {
  if (mode == Resample::Area) return avgpool_forward(rec, x, y);
  Dims d = dims(x, y);
  if (split_batch(rec.device(), {&x, &y}, "resample " + y.describe(), [&](int64_t n0, int64_t n) {
        resample_forward(rec, mode, batch_slice(x, n0, n), batch_slice(y, n0, n));
      }))
    return;
  rec.dispatch("resample_fwd", {texel(x), out(y)}, d, groups_1d(rec.device(), y.numel(), 256),
               {mode == Resample::Nearest ? 0u : 1u},
               {(mode == Resample::Nearest ? 0.0 : 8.0) * y.numel(), 4.0 * (x.numel() + y.numel()),
                name(mode) + shape_text(x.shape) + "->" + shape_text(y.shape)});
}

void resample_backward(Recorder& rec, Resample mode, const Tensor& dy, const Tensor& dx) {
  if (mode == Resample::Area) return avgpool_backward(rec, dy, dx);
  Dims d = dims(dx, dy);
  if (split_batch(rec.device(), {&dy, &dx}, "resample backward " + dx.describe(), [&](int64_t n0, int64_t n) {
        resample_backward(rec, mode, batch_slice(dy, n0, n), batch_slice(dx, n0, n));
      }))
    return;
  rec.dispatch("resample_bwd", {texel(dy), inout(dx)}, d, groups_1d(rec.device(), dx.numel(), 256),
               {mode == Resample::Nearest ? 0u : 1u},
               {(mode == Resample::Nearest ? 1.0 : 8.0) * dy.numel(), 4.0 * (2 * dx.numel() + dy.numel()),
                name(mode) + shape_text(dx.shape) + "->" + shape_text(dy.shape)});
}

}  // namespace vkdba::ops
