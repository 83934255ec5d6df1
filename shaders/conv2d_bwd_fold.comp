#version 450
#extension GL_GOOGLE_include_directive : require
// Reflection padding backward: dx[n,c,iy,ix] += the gradient of every padded position that
// mirrors onto (iy, ix). A gather (at most 3 sources per axis), so no atomics are needed.
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer G;  // [N*C, H+2*pad, W+2*pad]
layout(std430, binding = 1) buffer DX { float dx[]; };
layout(push_constant) uniform P { int NC, H, W, pad; } p;

int sources(int i, int n, int pad, out int s[3]) {
  int k = 0;
  s[k++] = i + pad;
  if (i >= 1 && i <= pad) s[k++] = pad - i;                      // mirrored from the low edge
  if (i <= n - 2 && i > n - 2 - pad) s[k++] = 2 * n - 2 - i + pad;  // and from the high edge
  return k;
}

void main() {
  uint id = linear_id();
  int HW = p.H * p.W;
  if (id >= uint(p.NC * HW)) return;
  int nc = int(id) / HW, r = int(id) - nc * HW, iy = r / p.W, ix = r - iy * p.W;
  int GH = p.H + 2 * p.pad, GW = p.W + 2 * p.pad;
  int sy[3], sx[3];
  int ny = sources(iy, p.H, p.pad, sy), nx = sources(ix, p.W, p.pad, sx);
  float acc = 0.0;
  for (int a = 0; a < ny; ++a)
    for (int b = 0; b < nx; ++b) acc += texelFetch(G, nc * GH * GW + sy[a] * GW + sx[b]).x;
  dx[id] += acc;
}
