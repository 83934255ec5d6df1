#version 450
#extension GL_GOOGLE_include_directive : require
// Backward of the fused residual / Jacobian / accumulation pass. Each invocation owns one pixel
// and recomputes r and J for each (source, channel) from the step's stored d and T, then takes
// dL/dH_ss, dL/dg_s, dL/dh_p, dL/de_p, dL/dw_p and dL/d(mean |r|) back through J and r to
// (a) the sampled (F, Gx, Gy): the pixel's own gradient gvo [B,S,C,N] x (dF, dGx, dGy, 0) and
//     its sample cell and bilinear weights; ba_bwd_scan / _fill / _gather then sum them into
//     the maps as a gather (no float atomics: one integer atomic per (pixel, source) gives
//     the pixel its slot in the cell's list);
// (b) the target features: dL/dF_t -= dL/dr (the pixel's own entries, no race);
// (c) the geometry: the sample position, P and [X]x, hence d_p and the pose (R, t), the
//     pose part as workgroup partials.
// STOPJ (flags & 2): J and the gradient maps are constants; only the residuals carry gradient.
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
#include "ba_common.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint S = 2;
#include "ba_push.glsl"
layout(binding = 0) uniform samplerBuffer fg;
layout(binding = 1) uniform samplerBuffer ft;
layout(std430, binding = 2) readonly buffer KB { float Kb[]; };
layout(std430, binding = 3) readonly buffer DB { float dep[]; };
layout(std430, binding = 4) readonly buffer TB { vec4 T[]; };
layout(std430, binding = 5) readonly buffer GP { float gpix[]; };
layout(std430, binding = 6) readonly buffer YB { float yv[]; };
layout(std430, binding = 7) readonly buffer GM { float gM[]; };
layout(std430, binding = 8) readonly buffer LA { float lam[]; };
layout(std430, binding = 9) readonly buffer GMI { float gmi[]; };
layout(std430, binding = 10) readonly buffer GHB { float ghbar[]; };
layout(std430, binding = 11) buffer GD { float gd[]; };
layout(std430, binding = 12) buffer GFT { float gft[]; };
layout(std430, binding = 13) writeonly buffer GV { vec4 gvo[]; };    // view from batch b0
layout(std430, binding = 14) writeonly buffer PT { float part[]; };
layout(std430, binding = 15) buffer CNT { uint cnt[]; };            // [B,S,N] pixels per cell
layout(std430, binding = 16) writeonly buffer INF { vec4 info[]; }; // [B,S,N] (ax, ay, cell, slot)
const uint n = 6 * S, KP = 12 * S;
shared float sh[16 * KP];

void main() {
  const uint bl = gl_WorkGroupID.y, b = bl + p.b0, g = gl_WorkGroupID.x, lid = gl_LocalInvocationID.x;
  const uint N = p.H * p.W, pxl = g * 64u + lid;
  const bool live = pxl < N;
  const bool stopj = (p.flags & 2u) != 0u;
  const uint pp = live ? pxl : 0u, o = (b * N + pp) * BA_NP, q = b * N + pp;
  const int i = int(pp / p.W), j = int(pp % p.W);
  const vec4 Kl = ba_level_K(Kb[9 * b], Kb[9 * b + 2], Kb[9 * b + 4], Kb[9 * b + 5], p.sx, p.sy);
  const float d = dep[q], l = lam[b * p.iters + p.k];
  const float gh = gpix[o] + ghbar[b], ge = gpix[o + 1];
  float gdp = 0.0;
  const uint row = gl_SubgroupID * KP;
  for (uint s = 0; s < S; ++s) {
    mat3 R;
    vec3 t;
    ba_pose(T[(b * S + s) * 4], T[(b * S + s) * 4 + 1], T[(b * S + s) * 4 + 2], R, t);
    BAGeo G = ba_geometry(Kl, R, t, d, i, j, int(p.H), int(p.W), p.z_min);
    vec3 gX = vec3(0.0), ga = vec3(0.0), gP0 = vec3(0.0), gP1 = vec3(0.0);
    float gu = 0.0, gv = 0.0;
    if (live) {
      // The cell (i0, j0) whose 2x2 texels the sample reads; -1: no sample.
      const uint qs = (b * S + s) * N;
      float cell = -1.0, slot = 0.0;
      if (G.valid) {
        const uint cl = uint(G.i0) * p.W + uint(G.j0);
        slot = float(atomicAdd(cnt[qs + cl], 1u));
        cell = float(cl);
      }
      info[qs + pp] = vec4(G.ax, G.ay, cell, slot);
    }
    if (live && G.valid) {
      // dL/dH_ss = [[A, Bm], [Bm^T, Cm]] (symmetric), with the damping's (1 + lambda) on the
      // diagonal; dL/dg = -y; dL/dw for this source. Vector types only (no indexed arrays).
      const uint mo = b * n * n + 6 * s * n + 6 * s;
      mat3 A, Bm, Cm;
      for (uint x = 0; x < 3; ++x)
        for (uint z = 0; z < 3; ++z) {
          A[z][x] = gM[mo + x * n + z] * (x == z ? 1.0 + l : 1.0);
          Bm[z][x] = gM[mo + x * n + 3 + z];
          Cm[z][x] = gM[mo + (3 + x) * n + 3 + z] * (x == z ? 1.0 + l : 1.0);
        }
      const uint yo = b * n + 6 * s, wo = o + 2 + 6 * s;
      const vec3 ggt = -vec3(yv[yo], yv[yo + 1], yv[yo + 2]), ggr = -vec3(yv[yo + 3], yv[yo + 4], yv[yo + 5]);
      const vec3 gwt = vec3(gpix[wo], gpix[wo + 1], gpix[wo + 2]), gwr = vec3(gpix[wo + 3], gpix[wo + 4], gpix[wo + 5]);
      const mat3 Bt = transpose(Bm);
      // As in ba_accum: J = gx a0 + gy a1, a_i = (P_i, X x P_i), Jd = (gx, gy) . pa. Per channel
      // dL/d(gx, gy) = Km (gx, gy) + r kv and dL/dr = (gx, gy) . kv + dL/d|r| sign(r), with the
      // 2x2 Km and kv formed once per pair; the geometry's gradient follows from the channel
      // sums Q = sum g g^T and u = sum g r after the loop.
      const vec3 t0 = G.P0, t1 = G.P1, r0 = cross(G.X, t0), r1 = cross(G.X, t1);
      const vec2 pa = vec2(dot(t0, G.a), dot(t1, G.a));
      const vec3 h0t = A * t0 + Bm * r0, h0r = Bt * t0 + Cm * r0;  // dL/dH_ss a_0
      const vec3 h1t = A * t1 + Bm * r1, h1r = Bt * t1 + Cm * r1;
      const float G00 = dot(t0, h0t) + dot(r0, h0r), G01 = dot(t0, h1t) + dot(r0, h1r);
      const float G11 = dot(t1, h1t) + dot(r1, h1r);
      const vec2 yh = vec2(dot(t0, ggt) + dot(r0, ggr), dot(t1, ggt) + dot(r1, ggr));
      const vec2 wh = vec2(dot(t0, gwt) + dot(r0, gwr), dot(t1, gwt) + dot(r1, gwr));
      const float k00 = 2.0 * (G00 + wh.x * pa.x + gh * pa.x * pa.x);
      const float k01 = 2.0 * G01 + wh.x * pa.y + wh.y * pa.x + 2.0 * gh * pa.x * pa.y;
      const float k11 = 2.0 * (G11 + wh.y * pa.y + gh * pa.y * pa.y);
      const vec2 kv = yh + ge * pa;
      float qxx = 0.0, qxy = 0.0, qyy = 0.0, ux = 0.0, uy = 0.0;
      const uint base = (bl * S + s) * p.C * N;  // fg and gv are views from batch b0
      for (uint c = 0; c < p.C; ++c) {
        vec3 val, du, dv;
        ba_sample(fg, int(base + c * N), int(p.W), G, val, du, dv);
        const uint to = (b * p.C + c) * N + pp;
        const float r = val.x - texelFetch(ft, int(to)).x, gx = val.y, gy = val.z;
        const float gr = gx * kv.x + gy * kv.y + gmi[b * p.C + c] * sign(r);
        float ggx = 0.0, ggy = 0.0;
        if (!stopj) {
          ggx = k00 * gx + k01 * gy + r * kv.x;
          ggy = k01 * gx + k11 * gy + r * kv.y;
          qxx += gx * gx;
          qxy += gx * gy;
          qyy += gy * gy;
          ux += gx * r;
          uy += gy * r;
        }
        gu += gr * du.x + ggx * du.y + ggy * du.z;
        gv += gr * dv.x + ggx * dv.y + ggy * dv.z;
        gvo[base + c * N + pp].xyz = vec3(gr, ggx, ggy);  // .w is never read
        gft[to] -= gr;
      }
      if (!stopj) {
        // dL/da_i from H_ss = A Q A^T, g_s = A u, w = A Q pa; dL/dpa from w, h = pa^T Q pa, e = pa . u.
        const vec2 qp = vec2(qxx * pa.x + qxy * pa.y, qxy * pa.x + qyy * pa.y);
        const vec3 g0t = 2.0 * (qxx * h0t + qxy * h1t) + ux * ggt + qp.x * gwt;
        const vec3 g0r = 2.0 * (qxx * h0r + qxy * h1r) + ux * ggr + qp.x * gwr;
        const vec3 g1t = 2.0 * (qxy * h0t + qyy * h1t) + uy * ggt + qp.y * gwt;
        const vec3 g1r = 2.0 * (qxy * h0r + qyy * h1r) + uy * ggr + qp.y * gwr;
        const vec2 gpa = vec2(qxx * wh.x + qxy * wh.y, qxy * wh.x + qyy * wh.y) + 2.0 * gh * qp + ge * vec2(ux, uy);
        // t_i = P_i, r_i = X x P_i, pa_i = P_i . a.
        gP0 = g0t + cross(g0r, G.X) + gpa.x * G.a;
        gP1 = g1t + cross(g1r, G.X) + gpa.y * G.a;
        gX = cross(t0, g0r) + cross(t1, g1r);
        ga = gpa.x * t0 + gpa.y * t1;
      }
      const float X = G.X.x, Y = G.X.y, Z = G.X.z, Z2 = Z * Z, Z3 = Z2 * Z, fx = Kl.x, fy = Kl.y;
      gX.x += gP0.z * (-fx / Z2) + gu * fx / Z;
      gX.y += gP1.z * (-fy / Z2) + gv * fy / Z;
      gX.z += gP0.x * (-fx / Z2) + gP0.z * (2.0 * fx * X / Z3) + gP1.y * (-fy / Z2) + gP1.z * (2.0 * fy * Y / Z3) -
              gu * fx * X / Z2 - gv * fy * Y / Z2;
      gdp += dot(gX, G.a);
    }
    // X = d (R q) + t and a = R q: dL/dR = (d gX + ga) q^T, dL/dt = gX.
    const vec3 gRq = d * gX + ga;
    for (uint r = 0; r < 3; ++r) {
      for (uint k = 0; k < 3; ++k) {
        const float v = subgroupAdd(gRq[r] * G.q[k]);
        if (subgroupElect()) sh[row + 12 * s + 3 * r + k] = v;
      }
      const float v = subgroupAdd(gX[r]);
      if (subgroupElect()) sh[row + 12 * s + 9 + r] = v;
    }
  }
  if (live) gd[q] += gdp;
  barrier();
  for (uint k = lid; k < KP; k += 64u) {
    float acc = 0.0;
    for (uint r = 0; r < gl_NumSubgroups; ++r) acc += sh[r * KP + k];
    part[(b * p.G + g) * KP + k] = acc;
  }
}
