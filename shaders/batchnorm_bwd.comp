#version 450
#extension GL_GOOGLE_include_directive : require
// Batch norm 2-D backward, one workgroup per channel, from the saved mean and invstd:
//   dbeta += sum dy, dgamma += sum dy*xhat,
//   dx += gamma*invstd*(dy - sum(dy)/M - xhat*sum(dy*xhat)/M)   (TRAIN=1, batch statistics)
//   dx += gamma*invstd*dy                                        (TRAIN=0, fixed statistics)
// SUMS=1 (one part of a batch split over the binding limit): sum(dy)/M and sum(dy*xhat)/M of
// the whole batch come from Means and only dx is written.
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x_id = 1) in;  // per device, as in batchnorm_fwd
layout(constant_id = 0) const uint TRAIN = 1;
layout(constant_id = 2) const uint SUMS = 0;
layout(binding = 0) uniform samplerBuffer X;
layout(binding = 1) uniform samplerBuffer DY;
layout(binding = 2) uniform samplerBuffer Gamma;
layout(binding = 3) uniform samplerBuffer Save;
layout(std430, binding = 4) buffer DX { float dx[]; };
layout(std430, binding = 5) buffer DG { float dgamma[]; };
layout(std430, binding = 6) buffer DB { float dbeta[]; };
layout(binding = 7) uniform samplerBuffer Means;  // [2, C]: mean dy, mean dy*xhat (SUMS=1)
layout(push_constant) uniform P { int N, C, HW; uint want_dx; } p;
#include "batchnorm_loops.glsl"

void main() {
  const int c = int(gl_WorkGroupID.x), lid = int(gl_LocalInvocationID.x), wg = int(gl_WorkGroupSize.x);
  const int M = p.N * p.HW;
  const float mean = texelFetch(Save, c).x, invstd = texelFetch(Save, p.C + c).x;
  float s = 0.0, sx = 0.0;
  if (SUMS == 0) {
    for (Cursor e = first(lid); e.n < p.N; advance(e, wg)) {
      const int idx = index_of(e, c);
      float d = texelFetch(DY, idx).x;
      s += d;
      sx += d * (texelFetch(X, idx).x - mean) * invstd;
    }
    s = block_sum(s);
    sx = block_sum(sx);
    if (lid == 0) {
      dgamma[c] += sx;
      dbeta[c] += s;
    }
  }
  if (p.want_dx == 0) return;
  const float k = texelFetch(Gamma, c).x * invstd;
  float ms = TRAIN != 0 ? s / float(M) : 0.0, msx = TRAIN != 0 ? sx / float(M) : 0.0;
  if (SUMS != 0) {
    ms = texelFetch(Means, c).x;
    msx = texelFetch(Means, p.C + c).x;
  }
  for (Cursor e = first(lid); e.n < p.N; advance(e, wg)) {
    const int idx = index_of(e, c);
    float xhat = (texelFetch(X, idx).x - mean) * invstd;
    dx[idx] += k * (texelFetch(DY, idx).x - ms - xhat * msx);
  }
}
