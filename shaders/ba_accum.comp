#version 450
#extension GL_GOOGLE_include_directive : require
//! variant cost -DCOST_ONLY=1
// One pass per level and step: residuals and Jacobians of every (pixel, source) pair, fused with
// the accumulation of the normal-equation blocks. Each invocation owns one pixel: it writes
// h_p, e_p, w_p and adds its share of H_ss, g_s, sum |r|, count, sum h and cost into its
// workgroup's partial sums (subgroup sums, then one row per subgroup in shared memory).
// J is never stored. COST_ONLY (the final state's diagnostics): only count and cost, no J, no
// h, e, w; the other totals are 0.
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
#include "ba_common.glsl"
#ifndef COST_ONLY
#define COST_ONLY 0
#endif
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint S = 2;
layout(constant_id = 1) const uint CMAX = 64;
#include "ba_push.glsl"
layout(binding = 0) uniform samplerBuffer fg;  // [B,S,C,H,W] x (F, Gx, Gy, 0)
layout(binding = 1) uniform samplerBuffer ft;  // [B,C,H,W]
layout(std430, binding = 2) readonly buffer KB { float Kb[]; };
layout(std430, binding = 3) readonly buffer DB { float dep[]; };
layout(std430, binding = 4) readonly buffer TB { vec4 T[]; };
layout(std430, binding = 5) writeonly buffer PX { float pix[]; };
layout(std430, binding = 6) writeonly buffer PT { float part[]; };
const uint KS = 27u * S + CMAX + 3u;  // shared row per subgroup
shared float sh[16 * KS];              // 64 invocations, subgroups of >= 4

void main() {
  const uint bl = gl_WorkGroupID.y, b = bl + p.b0, g = gl_WorkGroupID.x, lid = gl_LocalInvocationID.x;
  const uint N = p.H * p.W, pxl = g * 64u + lid;
  const bool live = pxl < N;
  const uint pp = live ? pxl : 0u;
  const int i = int(pp / p.W), j = int(pp % p.W);
  const vec4 Kl = ba_level_K(Kb[9 * b], Kb[9 * b + 2], Kb[9 * b + 4], Kb[9 * b + 5], p.sx, p.sy);
  const float d = dep[b * N + pp];
  const uint row = gl_SubgroupID * KS;
  if (subgroupElect())
    for (uint c = 0; c < p.C; ++c) sh[row + BA_ABS + c] = 0.0;
  float h = 0.0, e = 0.0, cnt = 0.0, cost = 0.0;
  float w[6 * S];
  for (uint s = 0; s < S; ++s) {
    mat3 R;
    vec3 t;
    ba_pose(T[(b * S + s) * 4], T[(b * S + s) * 4 + 1], T[(b * S + s) * 4 + 2], R, t);
    BAGeo G = ba_geometry(Kl, R, t, d, i, j, int(p.H), int(p.W), p.z_min);
    const float m = (live && G.valid) ? 1.0 : 0.0;
    cnt += m;
    // J = (Jt, Jr) = gx a0 + gy a1 with (gx, gy) the sampled gradient maps, a0 = (P0, X x P0),
    // a1 = (P1, X x P1), and Jd = (gx, gy) . pa with pa = (P0 . a, P1 . a): every per-channel
    // sum is one of the 2x2 Q = sum g g^T, u = sum g r, sum r^2, and H_ss = sum J J^T,
    // g_s = sum J r, w = sum J Jd, h, e follow from them once per pair.
    float qxx = 0.0, qxy = 0.0, qyy = 0.0, ux = 0.0, uy = 0.0;
    const int base = int((bl * S + s) * p.C * N);  // fg is a view from batch b0
    for (uint c = 0; c < p.C; ++c) {
      vec3 val, du, dv;
      ba_sample(fg, base + int(c * N), int(p.W), G, val, du, dv);
      const float r = m * (val.x - texelFetch(ft, int((b * p.C + c) * N + pp)).x);
#if COST_ONLY
      cost += r * r;
    }
    for (int k = 0; k < 27; ++k)
      if (subgroupElect()) sh[row + 27 * s + k] = 0.0;
#else
      const float gx = m * val.y, gy = m * val.z;
      qxx += gx * gx;
      qxy += gx * gy;
      qyy += gy * gy;
      ux += gx * r;
      uy += gy * r;
      cost += r * r;
      const float ab = subgroupAdd(abs(r));
      if (subgroupElect()) sh[row + BA_ABS + c] += ab;
    }
    // Blocks of J^T J in vector types (translation t, rotation r): no indexed arrays, which
    // lavapipe would keep in scratch memory.
    const vec3 t0 = G.P0, t1 = G.P1, r0 = cross(G.X, t0), r1 = cross(G.X, t1);
    const mat3 Htt = qxx * outerProduct(t0, t0) + qxy * (outerProduct(t0, t1) + outerProduct(t1, t0)) +
                     qyy * outerProduct(t1, t1);
    // column x = Jt[x] * Jr: Htr[x][y] = Jt[x] Jr[y]
    const mat3 Htr = qxx * outerProduct(r0, t0) + qxy * (outerProduct(r0, t1) + outerProduct(r1, t0)) +
                     qyy * outerProduct(r1, t1);
    const mat3 Hrr = qxx * outerProduct(r0, r0) + qxy * (outerProduct(r0, r1) + outerProduct(r1, r0)) +
                     qyy * outerProduct(r1, r1);
    const vec3 gt = ux * t0 + uy * t1, gr = ux * r0 + uy * r1;
    const vec2 pa = vec2(dot(t0, G.a), dot(t1, G.a));
    const vec2 qp = vec2(qxx * pa.x + qxy * pa.y, qxy * pa.x + qyy * pa.y);  // Q pa
    const vec3 wt = qp.x * t0 + qp.y * t1, wr = qp.x * r0 + qp.y * r1;
    h += dot(pa, qp);
    e += dot(pa, vec2(ux, uy));
    // Upper triangle of the 6x6 block, row-major, rows 0-2 translation, 3-5 rotation.
    float Hs[21];
    int kk = 0;
    for (int x = 0; x < 3; ++x) {
      for (int y = x; y < 3; ++y) Hs[kk++] = Htt[x][y];
      for (int y = 0; y < 3; ++y) Hs[kk++] = Htr[x][y];
    }
    for (int x = 0; x < 3; ++x)
      for (int y = x; y < 3; ++y) Hs[kk++] = Hrr[x][y];
    for (int k = 0; k < 21; ++k) {
      const float v = subgroupAdd(Hs[k]);
      if (subgroupElect()) sh[row + 27 * s + k] = v;
    }
    const float gs[6] = float[6](gt.x, gt.y, gt.z, gr.x, gr.y, gr.z);
    const float ws[6] = float[6](wt.x, wt.y, wt.z, wr.x, wr.y, wr.z);
    for (int k = 0; k < 6; ++k) {
      const float v = subgroupAdd(gs[k]);
      if (subgroupElect()) sh[row + 27 * s + 21 + k] = v;
      w[6 * s + k] = ws[k];
    }
#endif
  }
#if !COST_ONLY
  if (live) {
    const uint o = (b * N + pp) * BA_NP;
    pix[o] = h;
    pix[o + 1] = e;
    for (uint k = 0; k < 6 * S; ++k) pix[o + 2 + k] = w[k];
  }
#endif
  const float vc = subgroupAdd(cnt), vh = subgroupAdd(h), vq = subgroupAdd(cost);
  if (subgroupElect()) {
    sh[row + BA_CNT] = vc;
    sh[row + BA_SUMH] = vh;
    sh[row + BA_COST] = vq;
  }
  barrier();
  for (uint k = lid; k < BA_K1; k += 64u) {
    float acc = 0.0;
    for (uint q = 0; q < gl_NumSubgroups; ++q) acc += sh[q * KS + k];
    part[(b * p.G + g) * BA_K1 + k] = acc;
  }
}
