#include "kernels/depth_map.h"

namespace vkdba::ops {

static void check_same(const char* op, const Tensor& a, const Tensor& b) {
  if (a.numel() != b.numel()) fail(op, ": tensors ", a.describe(), " and ", b.describe(), " differ in size");
}

void disp_to_depth_forward(Recorder& rec, const Tensor& disp, const Tensor& depth, float min_depth, float max_depth) {
  check_same("disp_to_depth", disp, depth);
  if (!(min_depth > 0 && max_depth > min_depth)) fail("disp_to_depth: need 0 < min_depth < max_depth, got ", min_depth, ", ", max_depth);
  struct { uint32_t n; float a, b; } p{static_cast<uint32_t>(disp.numel()), 1.0f / max_depth, 1.0f / min_depth - 1.0f / max_depth};
  rec.dispatch("disp_to_depth", {texel(disp), out(depth)}, p, groups_1d(rec.device(), p.n, 256), {},
               {2.0 * p.n, 8.0 * p.n, shape_text(disp.shape)});
}

void disp_to_depth_backward(Recorder& rec, const Tensor& depth, const Tensor& gdepth, const Tensor& gdisp,
                            float min_depth, float max_depth) {
  check_same("disp_to_depth backward", depth, gdepth);
  check_same("disp_to_depth backward", depth, gdisp);
  struct { uint32_t n; float a, b; } p{static_cast<uint32_t>(depth.numel()), 1.0f / max_depth, 1.0f / min_depth - 1.0f / max_depth};
  rec.dispatch("disp_to_depth_bwd", {texel(depth), texel(gdepth), inout(gdisp)}, p,
               groups_1d(rec.device(), p.n, 256), {}, {4.0 * p.n, 16.0 * p.n, shape_text(depth.shape)});
}

// The disparity map's shader with a = 0, b = 1 is the reciprocal.
void reciprocal_forward(Recorder& rec, const Tensor& x, const Tensor& y) {
  check_same("reciprocal", x, y);
  struct { uint32_t n; float a, b; } p{static_cast<uint32_t>(x.numel()), 0.0f, 1.0f};
  rec.dispatch("disp_to_depth", {texel(x), out(y)}, p, groups_1d(rec.device(), p.n, 256), {},
               {1.0 * p.n, 8.0 * p.n, shape_text(x.shape)});
}

void reciprocal_backward(Recorder& rec, const Tensor& y, const Tensor& gy, const Tensor& gx) {
  check_same("reciprocal backward", y, gy);
  check_same("reciprocal backward", y, gx);
  struct { uint32_t n; float a, b; } p{static_cast<uint32_t>(y.numel()), 0.0f, 1.0f};
  rec.dispatch("disp_to_depth_bwd", {texel(y), texel(gy), inout(gx)}, p, groups_1d(rec.device(), p.n, 256), {},
               {3.0 * p.n, 16.0 * p.n, shape_text(y.shape)});
}

void mean_norm_forward(Recorder& rec, const Tensor& x, const Tensor& y, const Tensor& mean) {
  check_same("mean_norm", x, y);
  const int64_t B = x.dim(0);
  if (mean.numel() != B) fail("mean_norm: mean tensor ", mean.describe(), " needs ", B, " elements for ", x.describe());
  uint32_t n = static_cast<uint32_t>(x.numel() / B);
  rec.dispatch("mean_norm", {texel(x), out(y), out(mean)}, n, {static_cast<uint32_t>(B), 1, 1}, {},
               {2.0 * x.numel(), 12.0 * x.numel(), shape_text(x.shape)});
}

void mean_norm_backward(Recorder& rec, const Tensor& y, const Tensor& mean, const Tensor& gy, const Tensor& gx) {
  check_same("mean_norm backward", y, gy);
  check_same("mean_norm backward", y, gx);
  const int64_t B = y.dim(0);
  uint32_t n = static_cast<uint32_t>(y.numel() / B);
  rec.dispatch("mean_norm_bwd", {texel(y), texel(gy), texel(mean), inout(gx)}, n, {static_cast<uint32_t>(B), 1, 1}, {},
               {4.0 * y.numel(), 16.0 * y.numel(), shape_text(y.shape)});
}

}  // namespace vkdba::ops
