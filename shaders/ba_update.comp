#version 450
#extension GL_GOOGLE_include_directive : require
// Per pixel: back-substitution dd = -(e' + w . dxi) / h~, the step bound
// dd <- tau d tanh(dd / (tau d)) (flags & 1; 0 where d = 0) and the update d <- d + dd.
#include "common.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint S = 2;
#include "ba_push.glsl"
#include "ba_damped.glsl"
layout(std430, binding = 5) readonly buffer XI { float xi[]; };
layout(std430, binding = 6) writeonly buffer DO { float dout[]; };

void main() {
  const uint b = gl_WorkGroupID.y, pp = gl_WorkGroupID.x * 64u + gl_LocalInvocationID.x;
  const uint N = p.H * p.W, n = 6 * S;
  if (pp >= N) return;
  const uint o = (b * N + pp) * BA_NP;
  const BADamped t = ba_damped(b, N, b * N + pp);
  const float d = t.d;
  float v = t.ep;
  for (uint k = 0; k < n; ++k) v += pix[o + 2 + k] * xi[b * n + k];
  float dd = -v / t.ht;
  if ((p.flags & 1u) != 0u) {
    const float sc = p.tau * d;
    dd = d == 0.0 ? 0.0 : sc * tanh(clamp(dd / sc, -15.0, 15.0));  // clamped: tanh of a huge argument may be NaN
  }
  dout[b * N + pp] = d + dd;
}
