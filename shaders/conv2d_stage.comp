#version 450
#extension GL_GOOGLE_include_directive : require
// Stages a padded copy of a [NC, H, W] tensor as [NC, Hp, Wp] (Wp a multiple of 4) so the
// convolution GEMMs read rows as aligned vec4 texel fetches with no per-tap bounds or mirror
// arithmetic: (yp, xp) holds the source at (yp - pad, xp - pad), mirrored when REFLECT and within
// pad of the image, zero elsewhere (zero padding and the alignment tail).
#include "common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint REFLECT = 0;
layout(binding = 0) uniform samplerBuffer X;
layout(std430, binding = 1) writeonly buffer Y { vec4 y[]; };
// padx: the left padding when it differs from the top (a phase of a strided input gradient; may
// be negative: the copy starts inside the source).
layout(push_constant) uniform P { int NC, H, W, Hp, Wp4, pad, padx; } p;

int mirror(int i, int n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

void main() {
  uint id = linear_id();
  if (id >= uint(p.NC * p.Hp * p.Wp4)) return;
  int q = int(id), x4 = q % p.Wp4;
  q /= p.Wp4;
  int yp = q % p.Hp, nc = q / p.Hp;
  int iy = yp - p.pad;
  bool rowok = iy >= 0 && iy < p.H;
  if (REFLECT != 0 && iy >= -p.pad && iy < p.H + p.pad) {
    iy = mirror(iy, p.H);
    rowok = true;
  }
  vec4 v = vec4(0.0);
  if (rowok) {
    int base = (nc * p.H + iy) * p.W;
    for (int k = 0; k < 4; ++k) {
      int ix = x4 * 4 + k - p.padx;
      bool ok = ix >= 0 && ix < p.W;
      if (REFLECT != 0 && ix >= -p.pad && ix < p.W + p.pad) {
        ix = mirror(ix, p.W);
        ok = true;
      }
      if (ok) v[k] = texelFetch(X, base + ix).x;
    }
  }
  y[id] = v;
}
