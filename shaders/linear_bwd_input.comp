#version 450
#extension GL_GOOGLE_include_directive : require
// Fully connected backward to the input: dx[b,i] += sum_o dy[b,o] w[o,i].
#include "common.glsl"
layout(local_size_x = 64) in;
layout(binding = 0) uniform samplerBuffer DY;
layout(binding = 1) uniform samplerBuffer Wt;
layout(std430, binding = 2) buffer DX { float dx[]; };
layout(push_constant) uniform P { int B, I, O; } p;
void main() {
  int id = int(linear_id());
  if (id >= p.B * p.I) return;
  int b = id / p.I, i = id - b * p.I;
  float acc = 0.0;
  for (int o = 0; o < p.O; ++o) acc = fma(texelFetch(DY, b * p.O + o).x, texelFetch(Wt, o * p.I + i).x, acc);
  dx[id] += acc;
}
