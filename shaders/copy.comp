#version 450
#extension GL_GOOGLE_include_directive : require
// dst = src, read through a texel buffer (faster than storage loads on lavapipe, no slower on
// GPUs). The vec4 variant moves four floats per invocation; the host covers a tail with the
// scalar one.
//! variant vec4 -DVEC4=1
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer src;
#ifdef VEC4
layout(std430, binding = 1) writeonly buffer Dst { vec4 dst[]; };
#else
layout(std430, binding = 1) writeonly buffer Dst { float dst[]; };
#endif
layout(push_constant) uniform P { uint n; } p;  // in elements of dst
void main() {
  uint i = linear_id();
#ifdef VEC4
  if (i < p.n) dst[i] = texelFetch(src, int(i));
#else
  if (i < p.n) dst[i] = texelFetch(src, int(i)).x;
#endif
}
