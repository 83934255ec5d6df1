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
      const uint base = (bl * S + s) * p.C * N;  // fg and gv are views from batch b0
      for (uint c = 0; c < p.C; ++c) {
        vec3 val, du, dv;
        ba_sample(fg, int(base + c * N), int(p.W), G, val, du, dv);
        const uint to = (b * p.C + c) * N + pp;
        const float r = val.x - texelFetch(ft, int(to)).x;
        const vec3 Jt = val.y * G.P0 + val.z * G.P1;
        const vec3 Jr = cross(G.X, Jt);
        const float Jd = dot(Jt, G.a);
        const float gr = ge * Jd + gmi[b * p.C + c] * sign(r) + dot(Jt, ggt) + dot(Jr, ggr);
        float ggx = 0.0, ggy = 0.0;
        if (!stopj) {
          const vec3 gJt = r * ggt + Jd * gwt + 2.0 * (A * Jt + Bm * Jr);
          const vec3 gJr = r * ggr + Jd * gwr + 2.0 * (Bt * Jt + Cm * Jr);
          const float gJd = 2.0 * gh * Jd + ge * r + dot(Jt, gwt) + dot(Jr, gwr);
          const vec3 gB = gJt + cross(gJr, G.X) + gJd * G.a;
          gX += cross(Jt, gJr);
          ga += Jt * gJd;
          gP0 += val.y * gB;
          gP1 += val.z * gB;
          ggx = dot(gB, G.P0);
          ggy = dot(gB, G.P1);
        }
        gu += gr * du.x + ggx * du.y + ggy * du.z;
        gv += gr * dv.x + ggx * dv.y + ggy * dv.z;
        gvo[base + c * N + pp].xyz = vec3(gr, ggx, ggy);  // .w is never read
        gft[to] -= gr;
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
