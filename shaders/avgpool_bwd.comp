#version 450
#extension GL_GOOGLE_include_directive : require
// Adaptive average pooling backward as a gather over the output cells whose window holds the input.
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer DY;
layout(std430, binding = 1) buffer DX { float dx[]; };
layout(push_constant) uniform P { int NC, H, W, OH, OW; } p;
void main() {
  int id = int(linear_id());
  int HW = p.H * p.W;
  if (id >= p.NC * HW) return;
  int nc = id / HW, r = id - nc * HW, iy = r / p.W, ix = r - iy * p.W;
  // Candidate cells: windows are at most ceil(I/O)+1 wide, so scan a small bracket and test.
  int oyl = max(0, (iy * p.OH) / p.H - 1), oyh = min(p.OH - 1, ((iy + 1) * p.OH) / p.H + 1);
  int oxl = max(0, (ix * p.OW) / p.W - 1), oxh = min(p.OW - 1, ((ix + 1) * p.OW) / p.W + 1);
  float acc = 0.0;
  for (int oy = oyl; oy <= oyh; ++oy) {
    int y0 = (oy * p.H) / p.OH, y1 = ((oy + 1) * p.H + p.OH - 1) / p.OH;
    if (iy < y0 || iy >= y1) continue;
    for (int ox = oxl; ox <= oxh; ++ox) {
      int x0 = (ox * p.W) / p.OW, x1 = ((ox + 1) * p.W + p.OW - 1) / p.OW;
      if (ix < x0 || ix >= x1) continue;
      acc += texelFetch(DY, nc * p.OH * p.OW + oy * p.OW + ox).x / float((y1 - y0) * (x1 - x0));
    }
  }
  dx[id] += acc;
}
