#version 450
#extension GL_GOOGLE_include_directive : require
// Pointwise activations; OP: 0 ReLU, 1 ELU (alpha 1), 2 sigmoid. y may alias x.
#include "common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint OP = 0;
layout(std430, binding = 0) readonly buffer X { float x[]; };
layout(std430, binding = 1) writeonly buffer Y { float y[]; };
layout(push_constant) uniform P { uint n; } p;
void main() {
  uint i = linear_id();
  if (i >= p.n) return;
  float v = x[i];
  if (OP == 0) y[i] = max(v, 0.0);
  else if (OP == 1) y[i] = v > 0.0 ? v : exp(v) - 1.0;
  else y[i] = v >= 0.0 ? 1.0 / (1.0 + exp(-v)) : exp(v) / (1.0 + exp(v));  // no overflow either side
}
