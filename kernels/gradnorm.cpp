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
  // Over the binding limit: pass 1 over parts of whole workgroup slices (and whole 16-byte
  // groups of partials), each writing its partials where one dispatch would have.
  int64_t step = items_per_part(rec.device(), n, {4}, "grad_norm " + grads.describe());
  if (step < n) step -= step % (4 * pg);
  if (step <= 0) fail("grad_norm: the binding limit is below one part of ", 4 * pg, " elements of ", grads.describe());
  for (int64_t e0 = 0; e0 < n; e0 += step) {
    const int64_t len = std::min(step, n - e0), g0 = e0 / pg, gn = (len + pg - 1) / pg;
    struct { uint32_t n, per_group; } p1{uint32_t(len), uint32_t(pg)};
    rec.dispatch("gradnorm", {texel(flat_slice(grads, e0, len)), out(part.view(g0, {gn}))}, p1, {uint32_t(gn), 1, 1},
                 {}, {2.0 * len, 4.0 * len, shape_text(grads.shape)});
  }
  struct { uint32_t n; float max_norm; } p2{uint32_t(groups), max_norm};
  rec.dispatch("gradnorm_final", {texel(part), out(result.view(0, {4}))}, p2, {1, 1, 1}, {},
               {double(groups), 4.0 * groups, "partials"});
}

}  // namespace vkdba::ops
