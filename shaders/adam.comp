#version 450
#extension GL_GOOGLE_include_directive : require
// One Adam step over a flat parameter arena with parallel gradient and moment arenas, so every
// parameter of a network updates in one dispatch (PyTorch semantics, bias-corrected):
//   g = grad * scale (+ wd * param for L2 decay)       scale: the clipping factor, read on device
//   m = b1 m + (1-b1) g;  v = b2 v + (1-b2) g^2
//   param -= lr * (m / bc1) / (sqrt(v / bc2) + eps)     (decoupled decay first: param *= 1 - lr*wd)
#include "common.glsl"
layout(local_size_x = 256) in;
// Storage texel buffers, not storage buffers: lavapipe scalarises storage-buffer loads, and the
// step is bound by the three read-modify-write streams.
layout(binding = 0, r32f) uniform imageBuffer Param;
layout(binding = 1) uniform samplerBuffer Grad;
layout(binding = 2, r32f) uniform imageBuffer M;
layout(binding = 3, r32f) uniform imageBuffer V;
layout(binding = 4) uniform samplerBuffer Scale;  // Scale[0] multiplies every gradient
layout(push_constant) uniform P {
  uint n;
  float lr, b1, b2, eps, wd, bc1, bc2;
  float omb1, omb2;  // 1 - b1, 1 - b2 rounded from double on the host, as PyTorch does
  uint decoupled, use_scale;
} p;
void main() {
  uint i = linear_id();
  if (i >= p.n) return;
  const int k = int(i);
  float w = imageLoad(Param, k).x;
  float g = texelFetch(Grad, k).x;
  if (p.use_scale != 0) g *= texelFetch(Scale, 0).x;
  if (p.decoupled != 0) w *= 1.0 - p.lr * p.wd;
  else g += p.wd * w;
  float mi = p.b1 * imageLoad(M, k).x + p.omb1 * g;
  float vi = p.b2 * imageLoad(V, k).x + p.omb2 * g * g;
  imageStore(M, k, vec4(mi));
  imageStore(V, k, vec4(vi));
  imageStore(Param, k, vec4(w - p.lr * (mi / p.bc1) / (sqrt(vi) / sqrt(p.bc2) + p.eps)));
}
