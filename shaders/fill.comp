#version 450
#extension GL_GOOGLE_include_directive : require
// dst[i] = value
#include "common.glsl"
layout(local_size_x = 256) in;
layout(std430, binding = 0) writeonly buffer Dst { float dst[]; };
layout(push_constant) uniform P { uint n; float value; } p;
void main() {
  uint i = linear_id();
  if (i < p.n) dst[i] = p.value;
}
