#version 450
#extension GL_GOOGLE_include_directive : require
// Edge-aware smoothness of mean-normalised disparity (Monodepth2's get_smooth_loss):
//   n = disp / (mean(disp) + 1e-7) per image,
//   L = weight * ( mean |dn/dx| exp(-mean_c |dI/dx|) + mean |dn/dy| exp(-mean_c |dI/dy|) ),
// forward differences, means over B x h x (w-1) and B x (h-1) x w. disp [B,1,h,w], img [B,C,h,w].
// ORDER=2: second differences |n(q-1) - 2 n(q) + n(q+1)| weighted by exp(-mean_c |I(q+1) - I(q-1)| / 2),
// means over B x h x (w-2) and B x (h-2) x w: zero on any disparity linear in x or y, which a
// ground plane's disparity is in y (SfMLearner and GeoNet smooth to second order).
// Passes (variants), grids (groups, B):
//   stats: per-image partial sums of disp over chunks of 4096 -> msum [B, G1]
//   (base): per-workgroup sums of the x and y terms -> part [B*G2, 2] (then loss_finalize)
//   bwd1: per-image partial sums of gn * disp (gn = dL/dn), chunks of 4096 -> part [B, G1]
//   bwd2: gdisp += gn / (m + eps) - sum_q(gn_q disp_q) / ((m + eps)^2 h w)
//! variant stats -DPASS=0
//! variant bwd1 -DPASS=2
//! variant bwd2 -DPASS=3
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
#ifndef PASS
#define PASS 1
#endif
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint ORDER = 1;
layout(binding = 0) uniform samplerBuffer disp;
layout(binding = 1) uniform samplerBuffer img;
#if PASS == 0
layout(std430, binding = 2) writeonly buffer MS { float msum_out[]; };
#else
layout(std430, binding = 2) readonly buffer MS { float msum[]; };
#endif
#if PASS == 1 || PASS == 2
layout(std430, binding = 3) writeonly buffer Part { float part[]; };
#elif PASS == 3
layout(std430, binding = 3) readonly buffer Part { float part[]; };
layout(std430, binding = 4) buffer GD { float gdisp[]; };
#endif
layout(push_constant) uniform P { uint B, C, h, w, G1, G2; float weight; } p;
shared float red[2 * 64];
const float EPS = 1e-7;

#if PASS != 0
float mean_of(uint b) {
  float s = 0.0;
  for (uint g = 0; g < p.G1; ++g) s += msum[b * p.G1 + g];
  return s / float(p.h * p.w);
}
#endif
float edge(uint b, uint a, uint c2) {  // exp(-mean_c |I_a - I_c2|), a and c2 pixel indices
  float s = 0.0;
  for (uint c = 0; c < p.C; ++c) {
    int plane = int((b * p.C + c) * p.h * p.w);
    s += abs(texelFetch(img, plane + int(a)).r - texelFetch(img, plane + int(c2)).r);
  }
  return exp(-s / float(p.C));
}
float sgn(float v) { return v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : 0.0); }
float dv(uint b, uint pix) { return texelFetch(disp, int(b * p.h * p.w + pix)).r; }

// The second-order term at interior pixel q along step st (1: x, w: y): its edge weight and its
// signed second difference of n.
float edge2(uint b, uint q, uint st) {
  float s = 0.0;
  for (uint c = 0; c < p.C; ++c) {
    int plane = int((b * p.C + c) * p.h * p.w);
    s += abs(texelFetch(img, plane + int(q + st)).r - texelFetch(img, plane + int(q - st)).r);
  }
  return exp(-0.5 * s / float(p.C));
}
float d2(uint b, uint q, uint st, float inv) { return (dv(b, q - st) - 2.0 * dv(b, q) + dv(b, q + st)) * inv; }

#if PASS >= 2
// dL/dn at pixel (i, j) of image b, with inv = 1/(m + eps).
float grad_n(uint b, uint i, uint j, float inv) {
  uint q = i * p.w + j;
  if (ORDER == 2) {
    // Each interior term t spreads sgn * edge * c over (t-1, t, t+1) as (1, -2, 1).
    float cx = p.weight / float(p.B * p.h * (p.w - 2)), cy = p.weight / float(p.B * (p.h - 2) * p.w), g = 0.0;
    if (j >= 1 && j + 1 < p.w) g -= 2.0 * cx * edge2(b, q, 1u) * sgn(d2(b, q, 1u, inv));
    if (j >= 2) g += cx * edge2(b, q - 1, 1u) * sgn(d2(b, q - 1, 1u, inv));
    if (j + 2 < p.w) g += cx * edge2(b, q + 1, 1u) * sgn(d2(b, q + 1, 1u, inv));
    if (i >= 1 && i + 1 < p.h) g -= 2.0 * cy * edge2(b, q, p.w) * sgn(d2(b, q, p.w, inv));
    if (i >= 2) g += cy * edge2(b, q - p.w, p.w) * sgn(d2(b, q - p.w, p.w, inv));
    if (i + 2 < p.h) g += cy * edge2(b, q + p.w, p.w) * sgn(d2(b, q + p.w, p.w, inv));
    return g;
  }
  float cx = p.weight / float(p.B * p.h * (p.w - 1)), cy = p.weight / float(p.B * (p.h - 1) * p.w);
  float nq = dv(b, q) * inv, g = 0.0;
  if (j + 1 < p.w) g += cx * edge(b, q, q + 1) * sgn(nq - dv(b, q + 1) * inv);
  if (j > 0) g -= cx * edge(b, q - 1, q) * sgn(dv(b, q - 1) * inv - nq);
  if (i + 1 < p.h) g += cy * edge(b, q, q + p.w) * sgn(nq - dv(b, q + p.w) * inv);
  if (i > 0) g -= cy * edge(b, q - p.w, q) * sgn(dv(b, q - p.w) * inv - nq);
  return g;
}
#endif

#if PASS == 1
void reduce2(float a, float c, uint slot_base, bool two) {
  a = subgroupAdd(a);
  c = subgroupAdd(c);
  if (subgroupElect()) {
    red[gl_SubgroupID * 2] = a;
    red[gl_SubgroupID * 2 + 1] = c;
  }
  barrier();
  uint t = gl_LocalInvocationID.x;
  if (t < (two ? 2u : 1u)) {
    float acc = 0.0;
    for (uint sg = 0; sg < gl_NumSubgroups; ++sg) acc += red[sg * 2 + t];
    part[slot_base + t] = acc;
  }
}
#endif

void main() {
  const uint b = gl_WorkGroupID.y, HW = p.h * p.w;
#if PASS == 0 || PASS == 2
  // Chunks of 4096 pixels per workgroup: few partials per image, so readers loop over few.
  uint start = gl_WorkGroupID.x * 4096, end = min(start + 4096, HW);
#if PASS == 2
  const float inv = 1.0 / (mean_of(b) + EPS);
#endif
  float acc = 0.0;
  for (uint i = start + gl_LocalInvocationID.x; i < end; i += 256)
#if PASS == 0
    acc += dv(b, i);
#else
    acc += grad_n(b, i / p.w, i % p.w, inv) * dv(b, i);
#endif
  acc = subgroupAdd(acc);
  if (subgroupElect()) red[gl_SubgroupID] = acc;
  barrier();
  if (gl_LocalInvocationID.x == 0) {
    float s = 0.0;
    for (uint sg = 0; sg < gl_NumSubgroups; ++sg) s += red[sg];
#if PASS == 0
    msum_out[b * p.G1 + gl_WorkGroupID.x] = s;
#else
    part[b * p.G1 + gl_WorkGroupID.x] = s;
#endif
  }
#else
  const uint pix = gl_WorkGroupID.x * 256 + gl_LocalInvocationID.x;
  const bool in_range = pix < HW;
  const float inv = 1.0 / (mean_of(b) + EPS);
  const uint i = pix / p.w, j = pix % p.w;
#if PASS == 1
  float tx = 0.0, ty = 0.0;
  if (in_range) {
    if (ORDER == 2) {
      if (j >= 1 && j + 1 < p.w) tx = abs(d2(b, pix, 1u, inv)) * edge2(b, pix, 1u);
      if (i >= 1 && i + 1 < p.h) ty = abs(d2(b, pix, p.w, inv)) * edge2(b, pix, p.w);
    } else {
      float n = dv(b, pix) * inv;
      if (j + 1 < p.w) tx = abs(n - dv(b, pix + 1) * inv) * edge(b, pix, pix + 1);
      if (i + 1 < p.h) ty = abs(n - dv(b, pix + p.w) * inv) * edge(b, pix, pix + p.w);
    }
  }
  reduce2(tx, ty, (b * p.G2 + gl_WorkGroupID.x) * 2, true);
#else
  if (!in_range) return;
  float T = 0.0;
  for (uint g = 0; g < p.G1; ++g) T += part[b * p.G1 + g];
  gdisp[b * HW + pix] += grad_n(b, i, j, inv) * inv - T * inv * inv / float(HW);
#endif
#endif
}
