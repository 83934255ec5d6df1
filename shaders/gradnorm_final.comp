#version 450
#extension GL_GOOGLE_include_directive : require
// Sum of squares, pass 2: out = {clip scale, norm, sum of squares, 0}, where the clip scale is
// min(1, max_norm / (norm + 1e-6)) (1 when max_norm <= 0). The scale comes first so Adam can
// read it at offset 0; nothing is read back to the host inside a step.
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer Part;
layout(std430, binding = 1) writeonly buffer Out { float res[]; };
layout(push_constant) uniform P { uint n; float max_norm; } p;
shared float partial[256];
void main() {
  float acc = 0.0;
  for (uint i = gl_LocalInvocationID.x; i < p.n; i += gl_WorkGroupSize.x) acc += texelFetch(Part, int(i)).x;
  acc = subgroupAdd(acc);
  if (subgroupElect()) partial[gl_SubgroupID] = acc;
  barrier();
  if (gl_LocalInvocationID.x == 0) {
    float s = 0.0;
    for (uint k = 0; k < gl_NumSubgroups; ++k) s += partial[k];
    float norm = sqrt(s);
    res[0] = p.max_norm > 0.0 ? min(1.0, p.max_norm / (norm + 1e-6)) : 1.0;
    res[1] = norm;
    res[2] = s;
    res[3] = 0.0;
  }
}
