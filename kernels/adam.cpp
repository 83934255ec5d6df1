#include "kernels/adam.h"

#include <cmath>

namespace vkdba::ops {

void adam_step(Recorder& rec, const Tensor& params, const Tensor& grads, const Tensor& m, const Tensor& v,
               int64_t step, const AdamParams& p, const Tensor& grad_scale) {
  for (const Tensor* t : {&grads, &m, &v})
    if (t->numel() != params.numel())
      fail("adam: ", t->describe(), " must have as many elements as the parameters ", params.describe());
  if (step < 1) fail("adam: step counts from 1, got ", step);
  if (grad_scale.defined() && grad_scale.numel() < 1) fail("adam: gradient scale ", grad_scale.describe(), " is empty");
  if (split_flat(rec.device(), params.numel(), "adam " + params.describe(), [&](int64_t e0, int64_t n) {
        adam_step(rec, flat_slice(params, e0, n), flat_slice(grads, e0, n), flat_slice(m, e0, n), flat_slice(v, e0, n),
                  step, p, grad_scale);
      }))
    return;
  struct {
    uint32_t n;
    float lr, b1, b2, eps, wd, bc1, bc2, omb1, omb2;
    uint32_t decoupled, use_scale;
  } pc{uint32_t(params.numel()), float(p.lr), float(p.beta1), float(p.beta2), float(p.eps), float(p.weight_decay),
       float(1.0 - std::pow(p.beta1, double(step))), float(1.0 - std::pow(p.beta2, double(step))),
       float(1.0 - p.beta1), float(1.0 - p.beta2), p.decoupled ? 1u : 0u, grad_scale.defined() ? 1u : 0u};
  rec.dispatch("adam",
               {inout(params), texel(grads), inout(m), inout(v), texel(grad_scale.defined() ? grad_scale : grads),
                texel(params), texel(m), texel(v)},
               pc, groups_1d(rec.device(), params.numel(), 256), {},
               {12.0 * params.numel(), 28.0 * params.numel(), shape_text(params.shape)});
}

void zero_grad(Recorder& rec, const Tensor& grads) { rec.fill_zero(grads); }

}  // namespace vkdba::ops
