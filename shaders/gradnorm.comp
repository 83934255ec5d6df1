#version 450
#extension GL_GOOGLE_include_directive : require
// Sum of squares, pass 1: workgroup g writes sum x^2 over its slice of the gradient arena.
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer X;
layout(std430, binding = 1) writeonly buffer Part { float part[]; };
layout(push_constant) uniform P { uint n, per_group; } p;
shared float partial[256];
void main() {
  uint start = gl_WorkGroupID.x * p.per_group, end = min(start + p.per_group, p.n);
  float acc = 0.0;
  for (uint i = start + gl_LocalInvocationID.x; i < end; i += gl_WorkGroupSize.x) {
    float v = texelFetch(X, int(i)).x;
    acc = fma(v, v, acc);
  }
  acc = subgroupAdd(acc);
  if (subgroupElect()) partial[gl_SubgroupID] = acc;
  barrier();
  if (gl_LocalInvocationID.x == 0) {
    float r = 0.0;
    for (uint s = 0; s < gl_NumSubgroups; ++s) r += partial[s];
    part[gl_WorkGroupID.x] = r;
  }
}
