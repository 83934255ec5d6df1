#version 450
#extension GL_GOOGLE_include_directive : require
// Batch norm 2-D forward, one workgroup per channel. TRAIN=1: batch mean and biased variance
// (two passes, so large means do not cancel), running statistics updated with `momentum` and
// the unbiased variance (as PyTorch does); TRAIN=0: the running statistics normalise.
// Saves mean and 1/sqrt(var+eps) per channel for the backward.
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
// The workgroup size is chosen per device (kernels/batchnorm.cpp): lavapipe runs a workgroup's
// subgroups as coroutines switched at every barrier, so small workgroups pay there.
layout(local_size_x_id = 1) in;
layout(constant_id = 0) const uint TRAIN = 1;
layout(binding = 0) uniform samplerBuffer X;
layout(binding = 1) uniform samplerBuffer Gamma;
layout(binding = 2) uniform samplerBuffer Beta;
layout(std430, binding = 3) writeonly buffer Y { float y[]; };
layout(std430, binding = 4) buffer RM { float running_mean[]; };
layout(std430, binding = 5) buffer RV { float running_var[]; };
layout(std430, binding = 6) writeonly buffer Save { float save[]; };  // [2, C]: mean, invstd
layout(push_constant) uniform P { int N, C, HW; float eps, momentum; } p;
#include "batchnorm_loops.glsl"

void main() {
  const int c = int(gl_WorkGroupID.x), lid = int(gl_LocalInvocationID.x), wg = int(gl_WorkGroupSize.x);
  const int M = p.N * p.HW;
  const float count = float(M);
  float mean, invstd;
  if (TRAIN != 0) {
    // Sums of x - x0, x0 the channel's first value: a mean far from zero keeps its digits (a
    // constant channel's mean is x0 exactly), and the output below is (x - mean) * a.
    const float x0 = texelFetch(X, c * p.HW).x;
    float s = 0.0;
    for (Cursor e = first(lid); e.n < p.N; advance(e, wg)) s += texelFetch(X, index_of(e, c)).x - x0;
    mean = x0 + block_sum(s) / count;
    float q = 0.0;
    for (Cursor e = first(lid); e.n < p.N; advance(e, wg)) {
      float d = texelFetch(X, index_of(e, c)).x - mean;
      q += d * d;
    }
    float var = block_sum(q) / count;
    invstd = inversesqrt(var + p.eps);
    if (lid == 0) {
      float unbiased = count > 1.0 ? var * count / (count - 1.0) : var;
      running_mean[c] = (1.0 - p.momentum) * running_mean[c] + p.momentum * mean;
      running_var[c] = (1.0 - p.momentum) * running_var[c] + p.momentum * unbiased;
    }
  } else {
    mean = running_mean[c];
    invstd = inversesqrt(running_var[c] + p.eps);
  }
  if (lid == 0) {
    save[c] = mean;
    save[p.C + c] = invstd;
  }
  // (x - mean) * a + beta, not x * a + (beta - mean * a): with a small variance a is large
  // (1/sqrt(eps) ~ 316 for a constant channel) and x * a, mean * a would cancel to a few digits.
  const float a = texelFetch(Gamma, c).x * invstd, beta = texelFetch(Beta, c).x;
  for (Cursor e = first(lid); e.n < p.N; advance(e, wg)) {
    const int idx = index_of(e, c);
    y[idx] = (texelFetch(X, idx).x - mean) * a + beta;
  }
}
