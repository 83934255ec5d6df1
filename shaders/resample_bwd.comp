#version 450
#extension GL_GOOGLE_include_directive : require
// Resizing backward as a gather: each input sums the gradient of the outputs that read it,
// weighted as the forward weighted it (separable per axis), so there are no atomics.
#include "common.glsl"
#include "resample.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint MODE = 0;
layout(binding = 0) uniform samplerBuffer DY;
layout(std430, binding = 1) buffer DX { float dx[]; };
layout(push_constant) uniform P { int NC, H, W, OH, OW; } p;

// The outputs o along one axis that may read input i: a bracket, tested tap by tap below.
void bracket(int i, int I, int O, out int lo, out int hi) {
  if (MODE == 0) {
    lo = (i * O + I - 1) / I;  // smallest o with o*I >= i*O
    hi = ((i + 1) * O + I - 1) / I - 1;
  } else {
    lo = max(0, int(floor((float(i) - 0.5) * float(O) / float(I))) - 2);
    hi = min(O - 1, int(ceil((float(i) + 1.5) * float(O) / float(I))) + 2);
  }
}

// The weight with which output o reads input i along one axis.
float weight(int o, int i, int I, int O) {
  if (MODE == 0) return nearest_src(o, I, O) == i ? 1.0 : 0.0;
  Taps t = bilinear_taps(o, I, O);
  return (t.i0 == i ? 1.0 - t.l : 0.0) + (t.i1 == i ? t.l : 0.0);
}

void main() {
  int id = int(linear_id());
  int HW = p.H * p.W;
  if (id >= p.NC * HW) return;
  int nc = id / HW, r = id - nc * HW, iy = r / p.W, ix = r - iy * p.W;
  int y0, y1, x0, x1;
  bracket(iy, p.H, p.OH, y0, y1);
  bracket(ix, p.W, p.OW, x0, x1);
  float acc = 0.0;
  for (int oy = y0; oy <= y1; ++oy) {
    float wy = weight(oy, iy, p.H, p.OH);
    if (wy == 0.0) continue;
    float row = 0.0;
    for (int ox = x0; ox <= x1; ++ox) {
      float wx = weight(ox, ix, p.W, p.OW);
      if (wx != 0.0) row += wx * texelFetch(DY, nc * p.OH * p.OW + oy * p.OW + ox).x;
    }
    acc += wy * row;
  }
  dx[id] += acc;
}
