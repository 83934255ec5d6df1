#include "kernels/batchnorm.h"

#include "kernels/basic.h"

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

// Per-channel sums over a batch too large for one binding, part by part, into acc [C].
void channel_sums(Recorder& rec, const Tensor& x, const Tensor& mean, const Tensor& acc, uint32_t mode) {
  rec.fill_zero(acc);
  split_batch(rec.device(), {&x}, "batchnorm statistics " + x.describe(), [&](int64_t n0, int64_t n) {
    Tensor part = batch_slice(x, n0, n);
    struct { int N, C, HW; } pc{int(n), int(x.dim(1)), int(x.dim(2) * x.dim(3))};
    rec.dispatch("batchnorm_stats", {texel(part), texel(mean), inout(acc)}, pc, {uint32_t(x.dim(1)), 1, 1},
                 {mode, workgroup(rec.device(), part.numel() / x.dim(1))},
                 {2.0 * part.numel(), 4.0 * part.numel(), shape_text(part.shape)});
  });
}

// The forward of a batch over the binding limit: in training, the batch mean and (biased)
// variance in two passes over its parts, then each part normalised as in evaluation mode with
// those statistics (which also fills `save`), then the running statistics updated.
bool split_forward(Recorder& rec, const Tensor& x, const Tensor& gamma, const Tensor& beta, const Tensor& rmean,
                   const Tensor& rvar, const Tensor& y, const Tensor& save, const BatchNormParams& p) {
  const std::string what = "batchnorm " + x.describe();
  if (items_per_part(rec.device(), x.dim(0), {x.bytes() / x.dim(0)}, what) >= x.dim(0)) return false;
  BatchNormParams eval = p;
  eval.training = false;
  Tensor mean = rmean, var = rvar;
  if (p.training) {
    const int64_t C = x.dim(1);
    const double M = double(x.numel() / C);
    mean = make_tensor(rec.device(), {C}, "batchnorm.mean");
    var = make_tensor(rec.device(), {C}, "batchnorm.var");
    channel_sums(rec, x, mean, mean, 0);
    scale_shift(rec, mean, float(1.0 / M), 0.0f, mean);
    channel_sums(rec, x, mean, var, 1);
    scale_shift(rec, var, float(1.0 / M), 0.0f, var);
  }
  split_batch(rec.device(), {&x, &y}, what, [&](int64_t n0, int64_t n) {
    batchnorm_forward(rec, batch_slice(x, n0, n), gamma, beta, mean, var, batch_slice(y, n0, n), save, eval);
  });
  if (p.training) {
    const double M = double(x.numel() / x.dim(1));
    axpby(rec, 1.0f - p.momentum, rmean, p.momentum, mean, rmean);
    axpby(rec, 1.0f - p.momentum, rvar, float(p.momentum * (M > 1 ? M / (M - 1) : 1.0)), var, rvar);
  }
  return true;
}

// The backward of a batch over the binding limit. Evaluation mode has no batch coupling: each
// part adds its share. Training: sum(dy) and sum(dy*xhat) over all parts first (the parts'
// backward with no dx, into temporaries), then each part's dx from those means.
bool split_backward(Recorder& rec, const Tensor& x, const Tensor& gamma, const Tensor& save, const Tensor& dy,
                    const Tensor& dx, const Tensor& dgamma, const Tensor& dbeta, bool training) {
  const std::string what = "batchnorm backward " + x.describe();
  const int64_t N = x.dim(0), C = x.dim(1);
  if (items_per_part(rec.device(), N, {x.bytes() / N}, what) >= N) return false;
  if (!training) {
    split_batch(rec.device(), {&x, &dy, &dx}, what, [&](int64_t n0, int64_t n) {
      batchnorm_backward(rec, batch_slice(x, n0, n), gamma, save, batch_slice(dy, n0, n),
                         dx.defined() ? batch_slice(dx, n0, n) : Tensor{}, dgamma, dbeta, false);
    });
    return true;
  }
  Tensor s = make_tensor(rec.device(), {C}, "batchnorm.sum_dy"), sx = make_tensor(rec.device(), {C}, "batchnorm.sum_dy_xhat");
  split_batch(rec.device(), {&x, &dy}, what, [&](int64_t n0, int64_t n) {
    batchnorm_backward(rec, batch_slice(x, n0, n), gamma, save, batch_slice(dy, n0, n), Tensor{}, sx, s, true);
  });
  axpby(rec, 1.0f, sx, 1.0f, dgamma, dgamma);
  axpby(rec, 1.0f, s, 1.0f, dbeta, dbeta);
  if (!dx.defined()) return true;
  Tensor means = make_tensor(rec.device(), {2, C}, "batchnorm.means");
  rec.copy(s, means.view(0, {C}));
  rec.copy(sx, means.view(C, {C}));
  scale_shift(rec, means, float(1.0 / double(x.numel() / C)), 0.0f, means);
  split_batch(rec.device(), {&x, &dy, &dx}, what, [&](int64_t n0, int64_t n) {
    Tensor xp = batch_slice(x, n0, n), dyp = batch_slice(dy, n0, n), dxp = batch_slice(dx, n0, n);
    struct { int N, C, HW; uint32_t want_dx; } pc{int(n), int(C), int(x.dim(2) * x.dim(3)), 1u};
    rec.dispatch("batchnorm_bwd", {texel(xp), texel(dyp), texel(gamma), texel(save), inout(dxp), inout(dgamma),
                                   inout(dbeta), texel(means)},
                 pc, {uint32_t(C), 1, 1}, {1u, workgroup(rec.device(), xp.numel() / C), 1u},
                 {6.0 * xp.numel(), 16.0 * xp.numel(), shape_text(xp.shape)});
  });
  return true;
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
  if (split_forward(rec, x, gamma, beta, running_mean, running_var, y, save, p)) return;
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
  if (split_backward(rec, x, gamma, save, dy, dx, dgamma, dbeta, training)) return;
  struct { int N, C, HW; uint32_t want_dx; } pc{int(x.dim(0)), int(x.dim(1)), int(x.dim(2) * x.dim(3)),
                                                dx.defined() ? 1u : 0u};
  rec.dispatch("batchnorm_bwd",
               {texel(x), texel(dy), texel(gamma), texel(save), inout(dx.defined() ? dx : dgamma), inout(dgamma),
                inout(dbeta), texel(save)},
               pc, {uint32_t(c[0]), 1, 1}, {training ? 1u : 0u, workgroup(rec.device(), x.numel() / c[0]), 0u},
               {10.0 * x.numel(), 20.0 * x.numel(), shape_text(x.shape)});
}

}  // namespace vkdba::ops
