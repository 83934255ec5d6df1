#version 450
#extension GL_GOOGLE_include_directive : require
// Sums per-workgroup partials [groups, cols] column by column into sums[cols], then
//   out[0] (=, or += when accumulate) = weight * sum_k sums[k] / max(den_k, 1),
// k < slots, den_k = sums[slots + k] when the loss's denominators are data (cols = 2*slots),
// else the fixed den[k] from the push constants (cols = slots). Nothing leaves the device.
#include "common.glsl"
layout(local_size_x = 64) in;
layout(std430, binding = 0) readonly buffer Part { float part[]; };
layout(std430, binding = 1) buffer Sums { float sums[]; };
layout(std430, binding = 2) buffer Out { float outv[]; };
layout(push_constant) uniform P { uint groups, cols, slots, accumulate; float weight; float den[4]; } p;
shared float col_sum[8];
void main() {
  uint t = gl_LocalInvocationID.x;
  if (t < p.cols) {
    float acc = 0.0;
    for (uint g = 0; g < p.groups; ++g) acc += part[g * p.cols + t];
    col_sum[t] = acc;
    sums[t] = acc;
  }
  barrier();
  if (t == 0) {
    float L = 0.0;
    for (uint k = 0; k < p.slots; ++k) L += col_sum[k] / max(p.cols == p.slots ? p.den[k] : col_sum[p.slots + k], 1.0);
    outv[0] = p.weight * L + (p.accumulate != 0 ? outv[0] : 0.0);
  }
}
