#version 450
#extension GL_GOOGLE_include_directive : require
// Per-channel sums over one part of a batch too large for one binding (kernels/batchnorm.cpp
// splits it): MODE=0 acc[c] += sum x, MODE=1 acc[c] += sum (x - mean[c])^2. The two passes keep
// the variance free of the cancellation a sum of squares would have.
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x_id = 1) in;  // per device, as in batchnorm_fwd
layout(constant_id = 0) const uint MODE = 0;
layout(binding = 0) uniform samplerBuffer X;
layout(binding = 1) uniform samplerBuffer Mean;  // [C] (MODE=1)
layout(std430, binding = 2) buffer Acc { float acc[]; };
layout(push_constant) uniform P { int N, C, HW; } p;
#include "batchnorm_loops.glsl"

void main() {
  const int c = int(gl_WorkGroupID.x), lid = int(gl_LocalInvocationID.x), wg = int(gl_WorkGroupSize.x);
  const float mean = MODE != 0 ? texelFetch(Mean, c).x : 0.0;
  float s = 0.0;
  for (Cursor e = first(lid); e.n < p.N; advance(e, wg)) {
    const float d = texelFetch(X, index_of(e, c)).x - mean;
    s += MODE != 0 ? d * d : d;
  }
  s = block_sum(s);
  if (lid == 0) acc[c] += s;
}
