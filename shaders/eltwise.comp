#version 450
#extension GL_GOOGLE_include_directive : require
// Elementwise family; OP selects the variant at pipeline creation:
//   0: z = a*x + b*y      1: z = x*y      2: z = a*x + b (y unread)
// Each invocation handles 4 consecutive elements: per-invocation overhead dominates on
// lavapipe, and on GPUs the loads still coalesce.
#include "common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint OP = 0;
// Inputs through texel buffers: several times faster than storage loads on lavapipe.
layout(binding = 0) uniform samplerBuffer xs;
layout(binding = 1) uniform samplerBuffer ys;
layout(std430, binding = 2) writeonly buffer Z { float z[]; };
layout(push_constant) uniform P { uint n; float a; float b; } p;
void main() {
  uint base = 4u * linear_id();
  for (uint k = 0; k < 4u; ++k) {
    uint i = base + k;
    if (i >= p.n) return;
    float x = texelFetch(xs, int(i)).x;
    if (OP == 0) z[i] = p.a * x + p.b * texelFetch(ys, int(i)).x;
    else if (OP == 1) z[i] = x * texelFetch(ys, int(i)).x;
    else z[i] = p.a * x + p.b;
  }
}
