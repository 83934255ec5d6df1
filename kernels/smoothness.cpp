#include "kernels/smoothness.h"

#include <algorithm>

#include "host/runtime/split.h"
#include "kernels/photometric.h"

namespace vkdba::ops {

namespace {

constexpr int64_t kChunk = 4096;  // pixels per workgroup of the per-image sums

struct SmoothPush {
  uint32_t B, C, h, w, G1, G2;
  float weight;
};

SmoothPush check(const char* op, const Tensor& disp, const Tensor& img, int order) {
  if (order != 1 && order != 2) fail(op, ": order must be 1 or 2, not ", order);
  if (disp.rank() != 4 || disp.dim(1) != 1) fail(op, ": disparity ", disp.describe(), " must be [B,1,h,w]");
  if (disp.dim(2) < order + 1 || disp.dim(3) < order + 1)
    fail(op, ": disparity ", disp.describe(), " must be at least ", order + 1, "x", order + 1, " for order ", order);
  if (img.rank() != 4 || img.dim(0) != disp.dim(0) || img.dim(2) != disp.dim(2) || img.dim(3) != disp.dim(3))
    fail(op, ": image ", img.describe(), " does not match disparity ", disp.describe());
  const int64_t HW = disp.dim(2) * disp.dim(3);
  return {uint32_t(disp.dim(0)), uint32_t(img.dim(1)), uint32_t(disp.dim(2)), uint32_t(disp.dim(3)),
          uint32_t((HW + kChunk - 1) / kChunk), uint32_t((HW + 255) / 256), 0};
}

void ensure(Recorder& rec, Tensor& slot, const Shape& shape, const std::string& name) {
  if (!slot.defined() || slot.shape != shape) slot = make_tensor(rec.device(), shape, name);
}

// Images per pass: all of them unless the disparity and image bindings exceed the device's
// limit. The per-image sums of every part land in their rows of the same tensors.
int64_t images_per_part(const Device& dev, const Tensor& disp, const Tensor& img, const char* op) {
  const uint64_t px = uint64_t(disp.dim(2) * disp.dim(3)) * 4;
  return items_per_part(dev, disp.dim(0), {px, img.dim(1) * px, px}, std::string(op) + " " + img.describe());
}


}  // namespace

void smoothness_forward(Recorder& rec, const Tensor& disp, const Tensor& img, float weight, const Tensor& out,
                        bool accumulate, SmoothnessState& st, int order) {
  SmoothPush p = check("smoothness_forward", disp, img, order);
  p.weight = weight;
  if (out.numel() < 1) fail("smoothness_forward: output ", out.describe(), " is empty");
  ensure(rec, st.msum, {p.B, p.G1}, "smoothness.msum");
  ensure(rec, st.partials, {int64_t(p.B) * p.G2, 2}, "smoothness.partials");
  ensure(rec, st.sums, {4}, "smoothness.sums");
  const std::string label = shape_text(img.shape);
  const int64_t step = images_per_part(rec.device(), disp, img, "smoothness");
  for (int64_t b0 = 0; b0 < p.B; b0 += step) {
    // The push keeps the whole batch's B: the shader divides the means by it.
    const uint32_t nb = uint32_t(std::min<int64_t>(step, p.B - b0));
    const Tensor d = batch_slice(disp, b0, nb), im = batch_slice(img, b0, nb);
    // Rows of the per-image sums (copied when a part's rows do not start aligned).
    const Tensor ms = write_slice(rec, st.msum, b0, nb), part = write_slice(rec, st.partials, b0 * p.G2, nb * p.G2);
    const double n = double(nb) * p.h * p.w;
    rec.dispatch("smoothness_stats", {texel(d), texel(im), vkdba::out(ms)}, p, {p.G1, nb, 1}, {}, {n, 4 * n, label});
    rec.dispatch("smoothness", {texel(d), texel(im), in(ms), vkdba::out(part)}, p, {p.G2, nb, 1}, {uint32_t(order)},
                 {n * (12.0 + 8 * p.C), n * (8.0 + 8 * p.C), label});
    put_slice(rec, ms, st.msum, b0, nb);
    put_slice(rec, part, st.partials, b0 * p.G2, nb * p.G2);
  }
  const float dx = float(p.B) * p.h * (p.w - order), dy = float(p.B) * (p.h - order) * p.w;
  loss_finalize(rec, st.partials, int64_t(p.B) * p.G2, 2, 2, {dx, dy}, weight, accumulate, st.sums, out);
}

void smoothness_backward(Recorder& rec, const Tensor& disp, const Tensor& img, float weight,
                         const SmoothnessState& st, const Tensor& gdisp, Arena* arena, int order) {
  SmoothPush p = check("smoothness_backward", disp, img, order);
  p.weight = weight;
  if (gdisp.shape != disp.shape) fail("smoothness_backward: gradient ", gdisp.describe(), " should be ", shape_text(disp.shape));
  if (!st.msum.defined() || st.msum.shape != Shape{p.B, p.G1}) fail("smoothness_backward: state is not from a forward of this shape");
  Tensor part = arena ? arena->alloc({p.B, p.G1}, "smoothness.bwd_partials")
                      : make_tensor(rec.device(), {p.B, p.G1}, "smoothness.bwd_partials");
  const std::string label = shape_text(img.shape);
  const int64_t step = images_per_part(rec.device(), disp, img, "smoothness backward");
  for (int64_t b0 = 0; b0 < p.B; b0 += step) {
    // The push keeps the whole batch's B: the shader divides the means by it.
    const uint32_t nb = uint32_t(std::min<int64_t>(step, p.B - b0));
    const Tensor d = batch_slice(disp, b0, nb), im = batch_slice(img, b0, nb), gd = batch_slice(gdisp, b0, nb);
    const Tensor ms = read_slice(rec, st.msum, b0, nb), pt = write_slice(rec, part, b0, nb);
    const double n = double(nb) * p.h * p.w;
    rec.dispatch("smoothness_bwd1", {texel(d), texel(im), in(ms), vkdba::out(pt)}, p, {p.G1, nb, 1}, {uint32_t(order)},
                 {n * (30.0 + 16 * p.C), n * (20.0 + 16 * p.C), label});
    rec.dispatch("smoothness_bwd2", {texel(d), texel(im), in(ms), in(pt), inout(gd)}, p, {p.G2, nb, 1},
                 {uint32_t(order)}, {n * (30.0 + 16 * p.C), n * (28.0 + 16 * p.C), label});
  }
}

}  // namespace vkdba::ops
