#version 450
#extension GL_GOOGLE_include_directive : require
// One workgroup per batch element: sums the accumulation pass's per-workgroup partials into the
// totals, then (MLP = 1) runs the damping MLP on the mean |r| per channel:
// lambda = relu(FC3(relu(FC2(relu(FC1 m))))) + lambda_min, written to lambda[b, k].
#include "common.glsl"
layout(local_size_x = 128) in;
layout(constant_id = 0) const uint S = 2;
layout(constant_id = 1) const uint CMAX = 64;
layout(constant_id = 2) const uint MLP = 1;
#include "ba_push.glsl"
layout(std430, binding = 0) readonly buffer PT { float part[]; };
layout(std430, binding = 1) readonly buffer ML { float mlp[]; };
layout(std430, binding = 2) writeonly buffer TT { float tot[]; };
layout(std430, binding = 3) writeonly buffer LA { float lam[]; };
shared float tots[27 * S + CMAX + 3];
shared float h1[128], h2[128];

void main() {
  const uint b = gl_WorkGroupID.x, lid = gl_LocalInvocationID.x;
  for (uint k = lid; k < BA_K1; k += 128u) {
    float acc = 0.0;
    for (uint g = 0; g < p.G; ++g) acc += part[(b * p.G + g) * BA_K1 + k];
    tots[k] = acc;
    tot[b * BA_K1 + k] = acc;
  }
  if (MLP == 0) return;
  barrier();
  const float inv = 1.0 / max(tots[BA_CNT], 1.0);
  const uint C = p.C, w1 = 128 * C + 128, w2 = w1 + 128 * 128 + 128;
  float v = mlp[128 * C + lid];
  for (uint c = 0; c < C; ++c) v += mlp[lid * C + c] * (tots[BA_ABS + c] * inv);
  h1[lid] = max(v, 0.0);
  barrier();
  v = mlp[w1 + 128 * 128 + lid];
  for (uint c = 0; c < 128; ++c) v += mlp[w1 + lid * 128 + c] * h1[c];
  h2[lid] = max(v, 0.0);
  barrier();
  if (lid == 0) {
    float z = mlp[w2 + 128];
    for (uint c = 0; c < 128; ++c) z += mlp[w2 + c] * h2[c];
    lam[b * p.iters + p.k] = max(z, 0.0) + p.lambda_min;
  }
}
