#version 450
#extension GL_GOOGLE_include_directive : require
// dx += dy * f'(x), with f' written in terms of the saved output y:
// ReLU: y > 0; ELU: y > 0 ? 1 : y + 1 (= exp(x)); sigmoid: y (1 - y).
#include "common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint OP = 0;
layout(binding = 0) uniform samplerBuffer Yv;
layout(binding = 1) uniform samplerBuffer DY;
layout(std430, binding = 2) buffer DX { float dx[]; };
layout(push_constant) uniform P { uint n; } p;
void main() {
  uint i = linear_id();
  if (i >= p.n) return;
  float y = texelFetch(Yv, int(i)).x, d = texelFetch(DY, int(i)).x;
  float g;
  if (OP == 0) g = y > 0.0 ? 1.0 : 0.0;
  else if (OP == 1) g = y > 0.0 ? 1.0 : y + 1.0;
  else g = y * (1.0 - y);
  dx[i] += d * g;
}
