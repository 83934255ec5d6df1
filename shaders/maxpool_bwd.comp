#version 450
#extension GL_GOOGLE_include_directive : require
// Max pooling backward as a gather: each input sums dy over the windows that contain it and
// chose it (by the saved index), so overlapping windows need no atomics.
#include "common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const int K = 3;
layout(constant_id = 1) const int S = 2;
layout(constant_id = 2) const int PAD = 1;
layout(binding = 0) uniform samplerBuffer DY;
layout(binding = 1) uniform samplerBuffer Arg;
layout(std430, binding = 2) buffer DX { float dx[]; };
layout(push_constant) uniform P { int NC, H, W, OH, OW; } p;
void main() {
  int id = int(linear_id());
  int HW = p.H * p.W;
  if (id >= p.NC * HW) return;
  int nc = id / HW, r = id - nc * HW, iy = r / p.W, ix = r - iy * p.W;
  // Windows o with o*S - PAD <= i <= o*S - PAD + K - 1.
  int oy0 = max(0, (iy + PAD - K + S) / S), oy1 = min(p.OH - 1, (iy + PAD) / S);
  int ox0 = max(0, (ix + PAD - K + S) / S), ox1 = min(p.OW - 1, (ix + PAD) / S);
  float acc = 0.0;
  for (int oy = oy0; oy <= oy1; ++oy)
    for (int ox = ox0; ox <= ox1; ++ox) {
      int o = nc * p.OH * p.OW + oy * p.OW + ox;
      if (int(texelFetch(Arg, o).x) == r) acc += texelFetch(DY, o).x;
    }
  dx[id] += acc;
}
