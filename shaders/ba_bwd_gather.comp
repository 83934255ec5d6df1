#version 450
#extension GL_GOOGLE_include_directive : require
// The adjoint of the bilinear sampling as a gather: each invocation owns one texel of the
// sampled (F, Gx, Gy) maps [B,S,C,H,W] for GC channels and adds (+=) the gradients of the
// pixels whose sample cell is one of the four cells that read it, weighted by their bilinear
// weights. The cells' lists come from ba_bwd_scan / ba_bwd_fill; gv is ba_bwd_accum's
// per-pixel gradient. Texel fetches dominate on lavapipe, so the list walk (offsets, weights)
// is shared by GC channels, and one RGBA fetch gives the three offsets a row of cells needs.
#include "common.glsl"
// x, y: the texel; z: (batch from b0, source, channel group). No per-invocation integer
// division (lavapipe does those one lane at a time).
layout(local_size_x = 32, local_size_y = 2) in;
const int GC = 8;
layout(binding = 0) uniform samplerBuffer off;  // [B,S,N+1] x (off[i], off[i+1], off[i+2], 0)
layout(binding = 1) uniform samplerBuffer ent;  // [B,S,N] (ax, ay, pixel, 0)
layout(binding = 2) uniform samplerBuffer gv;   // [nb,S,C,N] (dF, dGx, dGy, 0), from batch b0
layout(std430, binding = 3) buffer GFG { float gfg[]; };  // [nb,S,C,N,3], from batch b0
layout(push_constant) uniform P { uint H, W, C, S, b0, CG; } p;

void main() {
  const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y), W = int(p.W);
  if (x >= W || y >= int(p.H)) return;
  const uint N = p.H * p.W, bs = gl_WorkGroupID.z / p.CG, c0 = (gl_WorkGroupID.z % p.CG) * uint(GC);
  const int nc = min(GC, int(p.C - c0)), t = y * W + x;
  const uint q = p.b0 * p.S + bs;
  const int ob = int(q * (N + 1u)), eb = int(q * N), gb = int((bs * p.C + c0) * N);
  vec3 acc[GC];
  for (int k = 0; k < GC; ++k) acc[k] = vec3(0.0);
  // Cell (y - dy, x - dx) reads this texel as its corner (dy, dx). Cells (cy, x - 1) and
  // (cy, x) are adjacent in the lists: one loop over both, the split point em gives dx.
  const int cx0 = max(x - 1, 0);
  for (int dy = 0; dy < 2; ++dy) {
    const int cy = y - dy;
    if (cy < 0 || cy > int(p.H) - 2) continue;
    const vec4 o = texelFetch(off, ob + cy * W + cx0);
    const int e0 = int(o.x), em = int(x == 0 ? o.x : o.y), e1 = int(x == 0 || x == W - 1 ? o.y : o.z);
    for (int e = e0; e < e1; ++e) {
      const vec4 f = texelFetch(ent, eb + e);
      const float w = (dy == 1 ? f.y : 1.0 - f.y) * (e < em ? f.x : 1.0 - f.x);
      const int px = gb + int(f.z);
      for (int k = 0; k < GC; ++k)
        if (k < nc) acc[k] += w * texelFetch(gv, px + k * int(N)).xyz;
    }
  }
  for (int k = 0; k < GC; ++k) {
    if (k >= nc) break;
    const uint o = 3u * ((bs * p.C + c0 + uint(k)) * N + uint(t));
    gfg[o] += acc[k].x;
    gfg[o + 1u] += acc[k].y;
    gfg[o + 2u] += acc[k].z;
  }
}
