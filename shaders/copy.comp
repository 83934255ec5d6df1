#version 450
#extension GL_GOOGLE_include_directive : require
// dst[i] = src[i]; the source is read through a texel buffer, which is faster on lavapipe and
// no slower on GPUs.
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer src;
layout(std430, binding = 1) writeonly buffer Dst { float dst[]; };
layout(push_constant) uniform P { uint n; } p;
void main() {
  uint i = linear_id();
  if (i < p.n) dst[i] = texelFetch(src, int(i)).x;
}
