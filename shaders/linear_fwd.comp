#version 450
#extension GL_GOOGLE_include_directive : require
// Fully connected: y[b,o] = sum_i x[b,i] w[o,i] + bias[o], one invocation per output.
#include "common.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint BIAS = 1;
layout(binding = 0) uniform samplerBuffer X;
layout(binding = 1) uniform samplerBuffer Wt;
layout(binding = 2) uniform samplerBuffer Bias;
layout(std430, binding = 3) writeonly buffer Y { float y[]; };
layout(push_constant) uniform P { int B, I, O; } p;
void main() {
  int id = int(linear_id());
  if (id >= p.B * p.O) return;
  int b = id / p.O, o = id - b * p.O;
  float acc = BIAS != 0 ? texelFetch(Bias, o).x : 0.0;
  for (int i = 0; i < p.I; ++i) acc = fma(texelFetch(X, b * p.I + i).x, texelFetch(Wt, o * p.I + i).x, acc);
  y[id] = acc;
}
