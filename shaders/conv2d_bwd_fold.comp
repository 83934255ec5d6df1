#version 450
#extension GL_GOOGLE_include_directive : require
// Reflection padding backward, border part: conv2d_gemm (ACCUM=2) has added every padded cell
// inside the image to dx and written the border cells to G; here each pixel within pad+1 of an
// edge gathers the border cells that mirror onto it (at most 3 per axis, itself excluded), so
// only the image's frame is visited. A gather: no atomics are needed.
// Sources are named scalars, not an indexed local array (those go to scratch memory on lavapipe).
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer G;  // [N*C, H+2*pad, W+2*pad], border cells only
layout(std430, binding = 1) buffer DX { float dx[]; };
// OLDTEX=1: dx's old values read as texels (buffer loads are scalarised on lavapipe).
layout(constant_id = 0) const uint OLDTEX = 0;
layout(binding = 2) uniform samplerBuffer DXold;
// interior=1 (a G holding every padded cell, from conv2d_bwd_input): BY = H, BX = W, so every
// pixel is visited, and its own cell is added too.
layout(push_constant) uniform P { int NC, H, W, pad, BY, BX, interior; } p;

// The k-th coordinate of an edge band of B (even) coordinates out of n: B/2 from each end.
int band(int k, int B, int n) { return B >= n ? k : (k < B / 2 ? k : n - B + k); }

void main() {
  int id = int(linear_id());
  // Part 1: the column bands of every row (H x BX per plane); part 2: the row bands of the
  // middle columns (BY x (W - BX) per plane).
  const int n1 = p.H * p.BX, n2 = p.BY * (p.W - p.BX);
  if (id >= p.NC * (n1 + n2)) return;
  int nc, iy, ix;
  if (id < p.NC * n1) {
    nc = id / n1;
    int r = id - nc * n1;
    iy = r / p.BX;
    ix = band(r - iy * p.BX, p.BX, p.W);
  } else {
    id -= p.NC * n1;
    nc = id / n2;
    int r = id - nc * n2, k = r / (p.W - p.BX);
    iy = band(k, p.BY, p.H);
    ix = p.BX / 2 + (r - k * (p.W - p.BX));
  }
  int GW = p.W + 2 * p.pad;
  int base = nc * (p.H + 2 * p.pad) * GW;
  // Padded rows/columns mirroring onto iy (ix): itself, from the low edge, from the high edge.
  int y0 = iy + p.pad, y1 = p.pad - iy, y2 = 2 * p.H - 2 - iy + p.pad;
  int x0 = ix + p.pad, x1 = p.pad - ix, x2 = 2 * p.W - 2 - ix + p.pad;
  bool hy1 = iy >= 1 && iy <= p.pad, hy2 = iy <= p.H - 2 && iy > p.H - 2 - p.pad;
  bool hx1 = ix >= 1 && ix <= p.pad, hx2 = ix <= p.W - 2 && ix > p.W - 2 - p.pad;
  float acc = p.interior != 0 ? texelFetch(G, base + y0 * GW + x0).x : 0.0;
  if (hx1) acc += texelFetch(G, base + y0 * GW + x1).x;
  if (hx2) acc += texelFetch(G, base + y0 * GW + x2).x;
  if (hy1) {
    acc += texelFetch(G, base + y1 * GW + x0).x;
    if (hx1) acc += texelFetch(G, base + y1 * GW + x1).x;
    if (hx2) acc += texelFetch(G, base + y1 * GW + x2).x;
  }
  if (hy2) {
    acc += texelFetch(G, base + y2 * GW + x0).x;
    if (hx1) acc += texelFetch(G, base + y2 * GW + x1).x;
    if (hx2) acc += texelFetch(G, base + y2 * GW + x2).x;
  }
  const int d = (nc * p.H + iy) * p.W + ix;
  if (p.interior != 0 || hy1 || hy2 || hx1 || hx2) dx[d] = (OLDTEX != 0 ? texelFetch(DXold, d).x : dx[d]) + acc;
}
