#include "kernels/linear.h"

namespace vkdba::ops {

namespace {
struct Dims { int B, I, O; };
Dims dims(const Tensor& x, const Tensor& w) {
  if (x.rank() != 2 || w.rank() != 2 || x.dim(1) != w.dim(1))
    fail("linear: input ", x.describe(), " and weight ", w.describe(), " must be [B,I] and [O,I]");
  return {int(x.dim(0)), int(x.dim(1)), int(w.dim(0))};
}
void check(const char* what, const Tensor& t, const Shape& s) {
  if (t.shape != s) fail("linear: ", what, " tensor ", t.describe(), " should be ", shape_text(s));
}
std::string label(const Dims& d) {
  return std::to_string(d.B) + "x" + std::to_string(d.I) + "->" + std::to_string(d.O);
}
}  // namespace

void linear_forward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& bias, const Tensor& y) {
  Dims d = dims(x, w);
  check("output", y, {d.B, d.O});
  if (bias.defined()) check("bias", bias, {d.O});
  rec.dispatch("linear_fwd", {texel(x), texel(w), texel(bias.defined() ? bias : w), out(y)}, d,
               groups_1d(rec.device(), y.numel(), 64), {bias.defined() ? 1u : 0u},
               {2.0 * d.B * d.I * d.O, 4.0 * (x.numel() + w.numel() + y.numel()), label(d)});
}

void linear_backward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& dy, const Tensor& dx,
                     const Tensor& dw, const Tensor& db) {
  Dims d = dims(x, w);
  check("output gradient", dy, {d.B, d.O});
  const double flops = 2.0 * d.B * d.I * d.O;
  if (dx.defined()) {
    check("input gradient", dx, x.shape);
    rec.dispatch("linear_bwd_input", {texel(dy), texel(w), inout(dx)}, d, groups_1d(rec.device(), dx.numel(), 64), {},
                 {flops, 4.0 * (dy.numel() + w.numel() + 2 * dx.numel()), label(d)});
  }
  if (db.defined()) check("bias gradient", db, {d.O});
  if (dw.defined()) {
    check("weight gradient", dw, w.shape);
    uint64_t n = uint64_t(d.O) * d.I + (db.defined() ? d.O : 0);
    rec.dispatch("linear_bwd_weight", {texel(x), texel(dy), inout(dw), inout(db.defined() ? db : dw)}, d,
                 groups_1d(rec.device(), n, 64), {db.defined() ? 1u : 0u},
                 {flops, 4.0 * (dy.numel() + x.numel() + 2 * w.numel()), label(d)});
  } else if (db.defined()) {
    fail("linear backward: a bias gradient needs the weight gradient too (", db.describe(), ")");
  }
}

}  // namespace vkdba::ops
