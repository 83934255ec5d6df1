#include "kernels/linear.h"

#include <algorithm>

#include "host/runtime/split.h"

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
// Rows per part when the batch's rows exceed the binding limit; rows of any width, so parts
// whose start is not aligned are copied (read_slice, write_slice).
int64_t rows_per_part(const Device& dev, const Dims& d, const char* what) {
  return items_per_part(dev, d.B, {}, what + label(d), {uint64_t(d.I) * 4, uint64_t(d.O) * 4});
}
}  // namespace

void linear_forward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& bias, const Tensor& y) {
  Dims d = dims(x, w);
  check("output", y, {d.B, d.O});
  if (bias.defined()) check("bias", bias, {d.O});
  if (const int64_t step = rows_per_part(rec.device(), d, "linear "); step < d.B) {
    for (int64_t n0 = 0; n0 < d.B; n0 += step) {
      const int64_t n = std::min(step, d.B - n0);
      const Tensor yp = write_slice(rec, y, n0, n);
      linear_forward(rec, read_slice(rec, x, n0, n), w, bias, yp);
      put_slice(rec, yp, y, n0, n);
    }
    return;
  }
  rec.dispatch("linear_fwd", {texel(x), texel(w), texel(bias.defined() ? bias : w), out(y)}, d,
               groups_1d(rec.device(), y.numel(), 64), {bias.defined() ? 1u : 0u},
               {2.0 * d.B * d.I * d.O, 4.0 * (x.numel() + w.numel() + y.numel()), label(d)});
}

void linear_backward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& dy, const Tensor& dx,
                     const Tensor& dw, const Tensor& db) {
  Dims d = dims(x, w);
  check("output gradient", dy, {d.B, d.O});
  // The parts add their shares of the weight and bias gradients in turn.
  if (const int64_t step = rows_per_part(rec.device(), d, "linear backward "); step < d.B) {
    for (int64_t n0 = 0; n0 < d.B; n0 += step) {
      const int64_t n = std::min(step, d.B - n0);
      const Tensor dxp = dx.defined() ? read_slice(rec, dx, n0, n) : dx;  // accumulated into
      linear_backward(rec, read_slice(rec, x, n0, n), w, read_slice(rec, dy, n0, n), dxp, dw, db);
      if (dx.defined()) put_slice(rec, dxp, dx, n0, n);
    }
    return;
  }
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
