#version 450
#extension GL_GOOGLE_include_directive : require
// dw[i] += sum over splits of part[s*n + i]: the second half of the split-K weight gradient.
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer Part;
layout(std430, binding = 1) buffer DW { float dw[]; };
// OLDTEX=1: dw's old values read as texels (buffer loads are scalarised on lavapipe).
layout(constant_id = 0) const uint OLDTEX = 0;
layout(binding = 2) uniform samplerBuffer DWold;
layout(push_constant) uniform P { uint n, splits; } p;
void main() {
  uint i = linear_id();
  if (i >= p.n) return;
  float acc = 0.0;
  for (uint s = 0; s < p.splits; ++s) acc += texelFetch(Part, int(s * p.n + i)).x;
  dw[i] = (OLDTEX != 0 ? texelFetch(DWold, int(i)).x : dw[i]) + acc;
}
