#version 450
#extension GL_GOOGLE_include_directive : require
// db[c] += sum_{n,pixels} dy[n,c,:]: one workgroup per channel; subgroup sums, then one value
// per subgroup through shared memory (any subgroup size).
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer DY;
layout(std430, binding = 1) buffer DB { float db[]; };
layout(push_constant) uniform P { int N, C, HW; } p;
shared float partial[256];
void main() {
  const int c = int(gl_WorkGroupID.x);
  float acc = 0.0;
  for (int n = 0; n < p.N; ++n) {
    int base = (n * p.C + c) * p.HW;
    for (int i = int(gl_LocalInvocationID.x); i < p.HW; i += int(gl_WorkGroupSize.x)) acc += texelFetch(DY, base + i).x;
  }
  acc = subgroupAdd(acc);
  if (subgroupElect()) partial[gl_SubgroupID] = acc;
  barrier();
  if (gl_LocalInvocationID.x == 0) {
    float r = 0.0;
    for (uint s = 0; s < gl_NumSubgroups; ++s) r += partial[s];
    db[c] += r;
  }
}
