#version 450
#extension GL_GOOGLE_include_directive : require
// Max pooling (K x K window, stride S, padding PAD whose cells never win), one
// invocation per output. Saves the winning input's in-plane index (as a float, exact below
// 2^24) so the backward needs no recomputation; ties go to the first in scan order.
#include "common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const int K = 3;
layout(constant_id = 1) const int S = 2;
layout(constant_id = 2) const int PAD = 1;
layout(binding = 0) uniform samplerBuffer X;
layout(std430, binding = 1) writeonly buffer Y { float y[]; };
layout(std430, binding = 2) writeonly buffer I { float arg[]; };
layout(push_constant) uniform P { int NC, H, W, OH, OW; } p;
void main() {
  int id = int(linear_id());
  int OHW = p.OH * p.OW;
  if (id >= p.NC * OHW) return;
  int nc = id / OHW, r = id - nc * OHW, oy = r / p.OW, ox = r - oy * p.OW;
  // As PyTorch: start at -inf with the window's first cell, take v > best or a NaN.
  float best = uintBitsToFloat(0xff800000u);
  int bi = max(oy * S - PAD, 0) * p.W + max(ox * S - PAD, 0);
  for (int ky = 0; ky < K; ++ky) {
    int iy = oy * S - PAD + ky;
    if (iy < 0 || iy >= p.H) continue;
    for (int kx = 0; kx < K; ++kx) {
      int ix = ox * S - PAD + kx;
      if (ix < 0 || ix >= p.W) continue;
      float v = texelFetch(X, nc * p.H * p.W + iy * p.W + ix).x;
      if (v > best || isnan(v)) {
        best = v;
        bi = iy * p.W + ix;
      }
    }
  }
  y[id] = best;
  arg[id] = float(bi);
}
