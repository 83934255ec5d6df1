#version 450
#extension GL_GOOGLE_include_directive : require
// Backward of the damping MLP and of the input statistics, one workgroup for the whole batch so
// the parameter gradients accumulate without races. Per batch element: dL/dlambda (damping of
// the pose blocks plus the per-pixel partials), the MLP's forward again, its backward into
// g_mlp (+=), and dL/dm_c / max(count, 1) (gm) and dL/dhbar / N (ghbar) for the next pass.
#include "common.glsl"
layout(local_size_x = 128) in;
layout(constant_id = 0) const uint S = 2;
#include "ba_push.glsl"
layout(std430, binding = 0) readonly buffer PT { float part[]; };
layout(std430, binding = 1) readonly buffer GLH { float glamH[]; };
layout(std430, binding = 2) readonly buffer TT { float tot[]; };
layout(std430, binding = 3) readonly buffer ML { float mlp[]; };
layout(std430, binding = 4) buffer GML { float gmlp[]; };
layout(std430, binding = 5) writeonly buffer GMO { float gm[]; };
layout(std430, binding = 6) writeonly buffer GHB { float ghbar[]; };
const uint KP = 12 * S;
shared float m[512], h1[128], h2[128], g1[128], g2[128], red[2];

void main() {
  const uint lid = gl_LocalInvocationID.x, C = p.C, N = p.H * p.W;
  const uint b0 = 128 * C, w1 = b0 + 128, b1 = w1 + 128 * 128, w2 = b1 + 128, b2 = w2 + 128;
  for (uint b = 0; b < p.B; ++b) {
    barrier();
    if (lid < 2) {
      float acc = lid == 0 ? glamH[b] : 0.0;
      for (uint g = 0; g < p.G; ++g) acc += part[(b * p.G + g) * KP + lid];
      red[lid] = acc;
    }
    const float inv = 1.0 / max(tot[b * BA_K1 + BA_CNT], 1.0);
    for (uint c = lid; c < C; c += 128u) m[c] = tot[b * BA_K1 + BA_ABS + c] * inv;
    barrier();
    float v = mlp[b0 + lid];
    for (uint c = 0; c < C; ++c) v += mlp[lid * C + c] * m[c];
    h1[lid] = max(v, 0.0);
    barrier();
    v = mlp[b1 + lid];
    for (uint c = 0; c < 128; ++c) v += mlp[w1 + lid * 128 + c] * h1[c];
    h2[lid] = max(v, 0.0);
    barrier();
    float z = mlp[b2];
    for (uint c = 0; c < 128; ++c) z += mlp[w2 + c] * h2[c];
    const float gz = z > 0.0 ? red[0] : 0.0;
    if (lid == 0) {
      gmlp[b2] += gz;
      ghbar[b] = red[1] / float(N);
    }
    gmlp[w2 + lid] += gz * h2[lid];
    g2[lid] = h2[lid] > 0.0 ? gz * mlp[w2 + lid] : 0.0;
    barrier();
    gmlp[b1 + lid] += g2[lid];
    for (uint c = 0; c < 128; ++c) gmlp[w1 + lid * 128 + c] += g2[lid] * h1[c];
    float a = 0.0;
    for (uint o = 0; o < 128; ++o) a += g2[o] * mlp[w1 + o * 128 + lid];
    g1[lid] = h1[lid] > 0.0 ? a : 0.0;
    barrier();
    gmlp[b0 + lid] += g1[lid];
    for (uint c = 0; c < C; ++c) gmlp[lid * C + c] += g1[lid] * m[c];
    for (uint c = lid; c < C; c += 128u) {
      float s = 0.0;
      for (uint o = 0; o < 128; ++o) s += g1[o] * mlp[o * C + c];
      gm[b * C + c] = s * inv;
    }
  }
}
