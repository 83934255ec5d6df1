#version 450
#extension GL_GOOGLE_include_directive : require
// Sigmoid disparity -> depth, as Monodepth2's disp_to_depth: depth = 1 / (a + b * disp),
// a = 1/max_depth, b = 1/min_depth - 1/max_depth, so disp in [0,1] gives depth in
// [min_depth, max_depth]. Backward (variant bwd): gdisp += gdepth * (-b) * depth^2.
//! variant bwd -DBACKWARD=1
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer X;  // forward: disp; backward: depth
#ifndef BACKWARD
layout(std430, binding = 1) writeonly buffer Y { float y[]; };
#else
layout(binding = 1) uniform samplerBuffer GY;
layout(std430, binding = 2) buffer GX { float gx[]; };
#endif
layout(push_constant) uniform P { uint n; float a, b; } p;
void main() {
  uint i = linear_id();
  if (i >= p.n) return;
  float v = texelFetch(X, int(i)).x;
#ifndef BACKWARD
  y[i] = 1.0 / (p.a + p.b * v);
#else
  gx[i] += texelFetch(GY, int(i)).x * (-p.b) * v * v;
#endif
}
