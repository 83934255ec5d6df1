#version 450
#extension GL_GOOGLE_include_directive : require
// A strided channel copy between NCHW tensors of the same N, H, W:
//   dst[n, dc0 + c, :] (= or +=) src[n, sc0 + c, :] for c < count.
// Concatenation writes each input at its channel offset; its backward (a split) adds each
// slice of the output gradient to an input gradient (ACCUM=1).
#include "common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint ACCUM = 0;
layout(binding = 0) uniform samplerBuffer Src;
layout(std430, binding = 1) buffer Dst { float dst[]; };
layout(push_constant) uniform P { int N, count, HW, src_C, src_c0, dst_C, dst_c0; } p;
void main() {
  int id = int(linear_id());
  int per_n = p.count * p.HW;
  if (id >= p.N * per_n) return;
  int n = id / per_n, r = id - n * per_n;  // r = c * HW + i: contiguous within each n
  float v = texelFetch(Src, (n * p.src_C + p.src_c0) * p.HW + r).x;
  int d = (n * p.dst_C + p.dst_c0) * p.HW + r;
  if (ACCUM != 0) dst[d] += v;
  else dst[d] = v;
}
