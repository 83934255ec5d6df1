#include "kernels/gradnorm.h"

#include <algorithm>

namespace vkdba::ops {

// Enough per workgroup that pass 2 (one workgroup) stays short, few enough for many groups.
static int64_t per_group(int64_t n) { return std::max<int64_t>(4096, (n + 4095) / 4096); }

int64_t gradnorm_scratch_elems(int64_t n) { return std::max<int64_t>(1, (n + per_group(n) - 1) / per_group(n)); }

void grad_norm(Recorder& rec, const Tensor& grads, const Tensor& result, float max_norm, Tensor scratch) {
  const int64_t n = grads.numel();
  if (n == 0) fail("grad_norm of the empty tensor ", grads.describe());
  if (result.numel() < 4) fail("grad_norm: output ", result.describe(), " needs 4 elements");
  const int64_t groups = gradnorm_scratch_elems(n), pg = per_group(n);
  if (!scratch.defined()) scratch = make_tensor(rec.device(), {groups}, "gradnorm.scratch");
  if (scratch.numel() < groups) fail("grad_norm: scratch ", scratch.describe(), " needs ", groups, " elements");
  Tensor part = scratch.view(0, {groups});
  struct { uint32_t n, per_group; } p1{uint32_t(n), uint32_t(pg)};
  rec.dispatch("gradnorm", {texel(grads), out(part)}, p1, {uint32_t(groups), 1, 1}, {},
               {2.0 * n, 4.0 * n, shape_text(grads.shape)});
  struct { uint32_t n; float max_norm; } p2{uint32_t(groups), max_norm};
  rec.dispatch("gradnorm_final", {texel(part), out(result.view(0, {4}))}, p2, {1, 1, 1}, {},
               {double(groups), 4.0 * groups, "partials"});
}

}  // namespace vkdba::ops
