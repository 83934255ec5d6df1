#include "kernels/avgpool.h"

namespace vkdba::ops {

namespace {
struct Dims { int NC, H, W, OH, OW; };
Dims dims(const char* op, const Tensor& x, const Tensor& y) {
  if (x.rank() != 4 || y.rank() != 4 || x.dim(0) != y.dim(0) || x.dim(1) != y.dim(1))
    fail(op, ": tensors ", x.describe(), " and ", y.describe(), " must be [N,C,H,W] with the same N and C");
  if (y.dim(2) > x.dim(2) || y.dim(3) > x.dim(3))
    fail(op, ": output ", y.describe(), " is larger than input ", x.describe());
  return {int(x.dim(0) * x.dim(1)), int(x.dim(2)), int(x.dim(3)), int(y.dim(2)), int(y.dim(3))};
}
Tensor as4(const Tensor& t) { return t.rank() == 2 ? t.reshape({t.dim(0), t.dim(1), 1, 1}) : t; }
}  // namespace

void avgpool_forward(Recorder& rec, const Tensor& x, const Tensor& y) {
  Dims d = dims("avgpool", x, y);
  if (split_batch(rec.device(), {&x, &y}, "avgpool " + x.describe(), [&](int64_t n0, int64_t n) {
        avgpool_forward(rec, batch_slice(x, n0, n), batch_slice(y, n0, n));
      }))
    return;
  rec.dispatch("avgpool_fwd", {texel(x), out(y)}, d, groups_1d(rec.device(), y.numel(), 256), {},
               {double(x.numel()), 4.0 * (x.numel() + y.numel()), shape_text(x.shape) + "->" + shape_text(y.shape)});
}

void avgpool_backward(Recorder& rec, const Tensor& dy, const Tensor& dx) {
  Dims d = dims("avgpool backward", dx, dy);
  if (split_batch(rec.device(), {&dy, &dx}, "avgpool backward " + dx.describe(), [&](int64_t n0, int64_t n) {
        avgpool_backward(rec, batch_slice(dy, n0, n), batch_slice(dx, n0, n));
      }))
    return;
  rec.dispatch("avgpool_bwd", {texel(dy), inout(dx)}, d, groups_1d(rec.device(), dx.numel(), 256), {},
               {double(dx.numel()), 4.0 * (2 * dx.numel() + dy.numel()), shape_text(dx.shape) + "->" + shape_text(dy.shape)});
}

void global_avgpool_forward(Recorder& rec, const Tensor& x, const Tensor& y) { avgpool_forward(rec, x, as4(y)); }
void global_avgpool_backward(Recorder& rec, const Tensor& dy, const Tensor& dx) { avgpool_backward(rec, as4(dy), dx); }

}  // namespace vkdba::ops
