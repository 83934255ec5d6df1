#include "kernels/batchnorm.h"

namespace vkdba::ops {

namespace {
void check(const char* what, const Tensor& t, const Shape& s) {
  if (t.shape != s) fail("batchnorm: ", what, " tensor ", t.describe(), " should be ", shape_text(s));
}
// Workgroup size: lavapipe switches coroutines per subgroup at every barrier, so there a
// workgroup is at most 32 lanes and no wider than the channel's N*H*W rounded up to a subgroup;
// GPUs take 256.
uint32_t workgroup(const Device& dev, int64_t per_channel) {
  if (!dev.info().is_cpu) return 256;
  uint32_t wg = 8;
  while (wg < 32 && wg < per_channel) wg *= 2;
  return wg;
}
Shape channels(const Tensor& x) {
  if (x.rank() != 4) fail("batchnorm: input must be [N,C,H,W], got ", x.describe());
  return {x.dim(1)};
}
}  // namespace

void batchnorm_forward(Recorder& rec, const Tensor& x, const Tensor& gamma, const Tensor& beta,
                       const Tensor& running_mean, const Tensor& running_var, const Tensor& y, const Tensor& save,
                       const BatchNormParams& p) {
  Shape c = channels(x);
  check("gamma", gamma, c);
  check("beta", beta, c);
  check("running_mean", running_mean, c);
  check("running_var", running_var, c);
  check("output", y, x.shape);
  check("save", save, {2, c[0]});
  struct { int N, C, HW; float eps, momentum; } pc{int(x.dim(0)), int(x.dim(1)), int(x.dim(2) * x.dim(3)), p.eps,
                                                   p.momentum};
  rec.dispatch("batchnorm_fwd",
               {texel(x), texel(gamma), texel(beta), out(y), inout(running_mean), inout(running_var), out(save)}, pc,
               {uint32_t(c[0]), 1, 1}, {p.training ? 1u : 0u, workgroup(rec.device(), x.numel() / c[0])},
               {(p.training ? 5.0 : 2.0) * x.numel(), (p.training ? 16.0 : 8.0) * x.numel(), shape_text(x.shape)});
}

void batchnorm_backward(Recorder& rec, const Tensor& x, const Tensor& gamma, const Tensor& save, const Tensor& dy,
                        const Tensor& dx, const Tensor& dgamma, const Tensor& dbeta, bool training) {
  Shape c = channels(x);
  check("gamma", gamma, c);
  check("save", save, {2, c[0]});
  check("output gradient", dy, x.shape);
  check("gamma gradient", dgamma, c);
  check("beta gradient", dbeta, c);
  if (dx.defined()) check("input gradient", dx, x.shape);
  struct { int N, C, HW; uint32_t want_dx; } pc{int(x.dim(0)), int(x.dim(1)), int(x.dim(2) * x.dim(3)),
                                                dx.defined() ? 1u : 0u};
  rec.dispatch("batchnorm_bwd",
               {texel(x), texel(dy), texel(gamma), texel(save), inout(dx.defined() ? dx : dgamma), inout(dgamma),
                inout(dbeta)},
               pc, {uint32_t(c[0]), 1, 1}, {training ? 1u : 0u, workgroup(rec.device(), x.numel() / c[0])},
               {10.0 * x.numel(), 20.0 * x.numel(), shape_text(x.shape)});
}

}  // namespace vkdba::ops
