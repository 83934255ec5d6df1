#version 450
#extension GL_GOOGLE_include_directive : require
// Fully connected backward to the parameters: invocations [0, O*I) do dw[o,i] += sum_b dy[b,o] x[b,i];
// the next O (when BIAS) do db[o] += sum_b dy[b,o].
#include "common.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint BIAS = 1;
layout(binding = 0) uniform samplerBuffer X;
layout(binding = 1) uniform samplerBuffer DY;
layout(std430, binding = 2) buffer DW { float dw[]; };
layout(std430, binding = 3) buffer DB { float db[]; };
layout(push_constant) uniform P { int B, I, O; } p;
void main() {
  int id = int(linear_id());
  int nw = p.O * p.I;
  if (id < nw) {
    int o = id / p.I, i = id - o * p.I;
    float acc = 0.0;
    for (int b = 0; b < p.B; ++b) acc = fma(texelFetch(DY, b * p.O + o).x, texelFetch(X, b * p.I + i).x, acc);
    dw[id] += acc;
  } else if (BIAS != 0 && id < nw + p.O) {
    int o = id - nw;
    float acc = 0.0;
    for (int b = 0; b < p.B; ++b) acc += texelFetch(DY, b * p.O + o).x;
    db[o] += acc;
  }
}
