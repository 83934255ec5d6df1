#version 450
#extension GL_GOOGLE_include_directive : require
// The second pass of a split-K convolution GEMM (conv2d_gemm over channel ranges, workgroup z):
// y[i] (=, or += with ACCUM) sum over splits of part[s*n + i] (+ bias[channel] with BIAS), in a
// fixed order, so results are deterministic (no float atomics).
#include "common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint ACCUM = 0;
layout(constant_id = 1) const uint BIAS = 0;
layout(binding = 0) uniform samplerBuffer Part;
layout(binding = 1) uniform samplerBuffer Bias;
layout(std430, binding = 2) buffer Y { float y[]; };
layout(push_constant) uniform P { uint n, splits, plane, M; } p;
void main() {
  uint i = linear_id();
  if (i >= p.n) return;
  float acc = BIAS != 0 ? texelFetch(Bias, int((i / p.plane) % p.M)).x : 0.0;
  for (uint s = 0; s < p.splits; ++s) acc += texelFetch(Part, int(s * p.n + i)).x;
  if (ACCUM != 0) y[i] += acc;
  else y[i] = acc;
}
