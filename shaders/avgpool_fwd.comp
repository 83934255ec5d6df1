#version 450
#extension GL_GOOGLE_include_directive : require
// Adaptive average pooling (PyTorch): output cell o averages inputs [floor(o*I/O), ceil((o+1)*I/O)).
// For integer factors this is the exact area average (area downsampling); O = 1 is global pooling.
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer X;
layout(std430, binding = 1) writeonly buffer Y { float y[]; };
layout(push_constant) uniform P { int NC, H, W, OH, OW; } p;
void main() {
  int id = int(linear_id());
  int OHW = p.OH * p.OW;
  if (id >= p.NC * OHW) return;
  int nc = id / OHW, r = id - nc * OHW, oy = r / p.OW, ox = r - oy * p.OW;
  int y0 = (oy * p.H) / p.OH, y1 = ((oy + 1) * p.H + p.OH - 1) / p.OH;
  int x0 = (ox * p.W) / p.OW, x1 = ((ox + 1) * p.W + p.OW - 1) / p.OW;
  float acc = 0.0;
  for (int iy = y0; iy < y1; ++iy)
    for (int ix = x0; ix < x1; ++ix) acc += texelFetch(X, nc * p.H * p.W + iy * p.W + ix).x;
  y[id] = acc / float((y1 - y0) * (x1 - x0));
}
