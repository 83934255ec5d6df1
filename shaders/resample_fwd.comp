#version 450
#extension GL_GOOGLE_include_directive : require
// Resizing to any output size, PyTorch semantics. MODE 0: nearest, source floor(o*I/O) in
// exact integer arithmetic. MODE 1: bilinear, align_corners=False: source (o+0.5)*I/O - 0.5,
// clamped at 0, with the scale I/O in float as PyTorch computes it.
#include "common.glsl"
#include "resample.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint MODE = 0;
layout(binding = 0) uniform samplerBuffer X;
layout(std430, binding = 1) writeonly buffer Y { float y[]; };
layout(push_constant) uniform P { int NC, H, W, OH, OW; } p;
void main() {
  int id = int(linear_id());
  int OHW = p.OH * p.OW;
  if (id >= p.NC * OHW) return;
  int nc = id / OHW, r = id - nc * OHW, oy = r / p.OW, ox = r - oy * p.OW;
  int base = nc * p.H * p.W;
  if (MODE == 0) {
    y[id] = texelFetch(X, base + nearest_src(oy, p.H, p.OH) * p.W + nearest_src(ox, p.W, p.OW)).x;
  } else {
    Taps ty = bilinear_taps(oy, p.H, p.OH), tx = bilinear_taps(ox, p.W, p.OW);
    float v00 = texelFetch(X, base + ty.i0 * p.W + tx.i0).x, v01 = texelFetch(X, base + ty.i0 * p.W + tx.i1).x;
    float v10 = texelFetch(X, base + ty.i1 * p.W + tx.i0).x, v11 = texelFetch(X, base + ty.i1 * p.W + tx.i1).x;
    y[id] = (1.0 - ty.l) * ((1.0 - tx.l) * v00 + tx.l * v01) + ty.l * ((1.0 - tx.l) * v10 + tx.l * v11);
  }
}
