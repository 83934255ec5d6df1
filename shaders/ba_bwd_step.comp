#version 450
#extension GL_GOOGLE_include_directive : require
// Backward, per pixel, of the step bound and depth back-substitution: from dL/dd_{k+1}, writes
// dL/dd_k (identity plus the bound's dependence on d), dL/d(dd) before the bound, and the
// workgroup partials of dL/ddxi = -sum_p g_dd w_p / h~_p.
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint S = 2;
#include "ba_push.glsl"
#include "ba_damped.glsl"
layout(std430, binding = 5) readonly buffer XI { float xi[]; };
layout(std430, binding = 6) readonly buffer GN { float gdn[]; };
layout(std430, binding = 7) writeonly buffer GD { float gd[]; };
layout(std430, binding = 8) writeonly buffer GDD { float gdd[]; };
layout(std430, binding = 9) writeonly buffer PT { float part[]; };
const uint n = 6 * S, KP = 12 * S;  // partial rows are 12S wide (shared with the other passes)
shared float sh[16 * n];

void main() {
  const uint b = gl_WorkGroupID.y, g = gl_WorkGroupID.x, lid = gl_LocalInvocationID.x;
  const uint N = p.H * p.W, pxl = g * 64u + lid;
  const bool live = pxl < N;
  const uint pp = live ? pxl : 0u, o = (b * N + pp) * BA_NP, q = b * N + pp;
  const BADamped t = ba_damped(b, N, q);
  const float d = t.d, ht = t.ht;
  float v = t.ep;
  for (uint k = 0; k < n; ++k) v += pix[o + 2 + k] * xi[b * n + k];
  const float dd = -v / ht;
  const float gn = live ? gdn[q] : 0.0;
  float g_d = gn, g_dd = gn;
  if ((p.flags & 1u) != 0u) {
    if (d == 0.0) {
      g_dd = 0.0;
    } else {
      const float th = tanh(clamp(dd / (p.tau * d), -15.0, 15.0)), sech2 = 1.0 - th * th;
      g_d += gn * (p.tau * th - sech2 * dd / d);
      g_dd = gn * sech2;
    }
  }
  if (live) {
    gd[q] = g_d;
    gdd[q] = g_dd;
  }
  const uint row = gl_SubgroupID * n;
  for (uint k = 0; k < n; ++k) {
    const float s = subgroupAdd(-g_dd * pix[o + 2 + k] / ht);
    if (subgroupElect()) sh[row + k] = s;
  }
  barrier();
  for (uint k = lid; k < n; k += 64u) {
    float acc = 0.0;
    for (uint r = 0; r < gl_NumSubgroups; ++r) acc += sh[r * n + k];
    part[(b * p.G + g) * KP + k] = acc;
  }
}
