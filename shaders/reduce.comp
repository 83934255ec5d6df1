#version 450
#extension GL_GOOGLE_include_directive : require
// One pass of a two-pass reduction: workgroup g reduces x[g*per_group .. +per_group) to y[g],
// times `scale`. Subgroup reductions first, then one value per subgroup through shared
// memory, so any subgroup size works (4 and 8 on lavapipe, 32 or 64 on GPUs).
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint OP = 0;  // 0 sum, 1 max
layout(binding = 0) uniform samplerBuffer x;  // texel reads: faster than storage loads on lavapipe
layout(std430, binding = 1) writeonly buffer Y { float y[]; };
layout(push_constant) uniform P { uint n; uint per_group; float scale; } p;
shared float partial[256];

float combine(float a, float b) { return OP == 0 ? a + b : max(a, b); }

void main() {
  const float identity = OP == 0 ? 0.0 : -FLT_BIG;
  uint start = gl_WorkGroupID.x * p.per_group;
  uint end = min(start + p.per_group, p.n);
  float acc = identity;
  for (uint i = start + gl_LocalInvocationID.x; i < end; i += gl_WorkGroupSize.x) acc = combine(acc, texelFetch(x, int(i)).x);
  acc = OP == 0 ? subgroupAdd(acc) : subgroupMax(acc);
  if (subgroupElect()) partial[gl_SubgroupID] = acc;
  barrier();
  if (gl_LocalInvocationID.x == 0) {
    float r = identity;
    for (uint s = 0; s < gl_NumSubgroups; ++s) r = combine(r, partial[s]);
    y[gl_WorkGroupID.x] = OP == 0 ? r * p.scale : r;
  }
}
