#include "kernels/activation.h"

namespace vkdba::ops {

static const char* name(Activation a) {
  return a == Activation::ReLU ? "relu" : a == Activation::ELU ? "elu" : "sigmoid";
}

void activation_forward(Recorder& rec, Activation a, const Tensor& x, const Tensor& y) {
  if (x.numel() != y.numel()) fail("activation ", name(a), ": ", x.describe(), " and ", y.describe(), " differ in size");
  if (split_flat(rec.device(), x.numel(), std::string("activation ") + name(a) + " " + x.describe(),
                 [&](int64_t e0, int64_t k) { activation_forward(rec, a, flat_slice(x, e0, k), flat_slice(y, e0, k)); }))
    return;
  uint32_t n = uint32_t(x.numel());
  rec.dispatch("activation_fwd", {in(x), out(y)}, n, groups_1d(rec.device(), n, 256), {uint32_t(a)},
               {4.0 * n, 8.0 * n, std::string(name(a)) + " " + shape_text(x.shape)});
}

void activation_backward(Recorder& rec, Activation a, const Tensor& y, const Tensor& dy, const Tensor& dx) {
  if (y.numel() != dy.numel() || y.numel() != dx.numel())
    fail("activation ", name(a), " backward: ", y.describe(), ", ", dy.describe(), " and ", dx.describe(),
         " differ in size");
  if (split_flat(rec.device(), y.numel(), std::string("activation ") + name(a) + " backward " + dx.describe(),
                 [&](int64_t e0, int64_t k) {
                   activation_backward(rec, a, flat_slice(y, e0, k), flat_slice(dy, e0, k), flat_slice(dx, e0, k));
                 }))
    return;
  uint32_t n = uint32_t(y.numel());
  rec.dispatch("activation_bwd", {texel(y), texel(dy), inout(dx)}, n, groups_1d(rec.device(), n, 256), {uint32_t(a)},
               {3.0 * n, 16.0 * n, std::string(name(a)) + " " + shape_text(y.shape)});
}

}  // namespace vkdba::ops
