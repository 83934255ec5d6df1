#version 450
#extension GL_GOOGLE_include_directive : require
// Bilinear resize [N,h,w] -> [N,H,W] with the align_corners=False rule (what Monodepth2 does
// to bring a coarse depth to the input resolution before warping): src = (dst+0.5)*h/H - 0.5,
// clamped below at 0; taps y0 = floor(src), y1 = min(y0+1, h-1).
// Forward: one invocation per fine pixel. Backward (variant bwd): one invocation per coarse
// pixel, gathering from the fine pixels whose taps touch it (deterministic, no atomics), +=.
//! variant bwd -DBACKWARD=1
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer x;  // forward: coarse; backward: fine gradient
layout(std430, binding = 1) buffer Y { float y[]; };  // forward: fine (=); backward: coarse gradient (+=)
layout(push_constant) uniform P { uint N, h, w, H, W; } p;

void taps(uint dst, uint n_in, uint n_out, out uint i0, out uint i1, out float f) {
  float s = max((float(dst) + 0.5) * float(n_in) / float(n_out) - 0.5, 0.0);
  i0 = min(uint(floor(s)), n_in - 1);
  i1 = min(i0 + 1, n_in - 1);
  f = s - float(i0);
}
float weight(uint dst, uint n_in, uint n_out, uint i) {
  uint i0, i1;
  float f;
  taps(dst, n_in, n_out, i0, i1, f);
  return (i0 == i ? 1.0 - f : 0.0) + (i1 == i ? f : 0.0);
}

void main() {
  uint id = linear_id();
#ifndef BACKWARD
  if (id >= p.N * p.H * p.W) return;
  uint n = id / (p.H * p.W), r = id % (p.H * p.W), Y_ = r / p.W, X_ = r % p.W;
  uint y0, y1, x0, x1;
  float fy, fx;
  taps(Y_, p.h, p.H, y0, y1, fy);
  taps(X_, p.w, p.W, x0, x1, fx);
  int base = int(n * p.h * p.w);
  float a = texelFetch(x, base + int(y0 * p.w + x0)).r, b = texelFetch(x, base + int(y0 * p.w + x1)).r;
  float c = texelFetch(x, base + int(y1 * p.w + x0)).r, d = texelFetch(x, base + int(y1 * p.w + x1)).r;
  y[id] = mix(mix(a, b, fx), mix(c, d, fx), fy);
#else
  if (id >= p.N * p.h * p.w) return;
  uint n = id / (p.h * p.w), r = id % (p.h * p.w), i = r / p.w, j = r % p.w;
  // Fine rows whose source coordinate lies in [i-1, i+1], widened by one.
  float sy = float(p.H) / float(p.h), sx = float(p.W) / float(p.w);
  int ylo = max(int(floor((float(i) - 0.5) * sy - 0.5)) - 1, 0);
  int yhi = min(int(ceil((float(i) + 1.5) * sy - 0.5)) + 1, int(p.H) - 1);
  int xlo = max(int(floor((float(j) - 0.5) * sx - 0.5)) - 1, 0);
  int xhi = min(int(ceil((float(j) + 1.5) * sx - 0.5)) + 1, int(p.W) - 1);
  float acc = 0.0;
  int base = int(n * p.H * p.W);
  for (int Y_ = ylo; Y_ <= yhi; ++Y_) {
    float wy = weight(uint(Y_), p.h, p.H, i);
    if (wy == 0.0) continue;
    float row = 0.0;
    for (int X_ = xlo; X_ <= xhi; ++X_) {
      float wx = weight(uint(X_), p.w, p.W, j);
      if (wx != 0.0) row += wx * texelFetch(x, base + Y_ * int(p.W) + X_).r;
    }
    acc += wy * row;
  }
  y[id] += acc;
#endif
}
