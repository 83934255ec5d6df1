#version 450
#extension GL_GOOGLE_include_directive : require
// One Adam step over a flat parameter arena with parallel gradient and moment arenas, so every
// parameter of a network updates in one dispatch (PyTorch semantics, bias-corrected):
//   g = grad * scale (+ wd * param for L2 decay)       scale: the clipping factor, read on device
//   m = b1 m + (1-b1) g;  v = b2 v + (1-b2) g^2
//   param -= lr * (m / bc1) / (sqrt(v / bc2) + eps)     (decoupled decay first: param *= 1 - lr*wd)
#include "common.glsl"
layout(local_size_x = 256) in;
// Param, M and V are each bound twice: read as texels (lavapipe scalarises storage-buffer loads,
// and imageLoad/imageStore are slower still) and written as storage buffers. Each invocation
// reads its own element before writing it, so the two views never race.
layout(std430, binding = 0) writeonly buffer Param { float param[]; };
layout(binding = 1) uniform samplerBuffer Grad;
layout(std430, binding = 2) writeonly buffer M { float m[]; };
layout(std430, binding = 3) writeonly buffer V { float v[]; };
layout(binding = 4) uniform samplerBuffer Scale;  // Scale[0] multiplies every gradient
layout(binding = 5) uniform samplerBuffer ParamOld;
layout(binding = 6) uniform samplerBuffer MOld;
layout(binding = 7) uniform samplerBuffer VOld;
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
  float w = texelFetch(ParamOld, k).x;
  float g = texelFetch(Grad, k).x;
  if (p.use_scale != 0) g *= texelFetch(Scale, 0).x;
  if (p.decoupled != 0) w *= 1.0 - p.lr * p.wd;
  else g += p.wd * w;
  float mi = p.b1 * texelFetch(MOld, k).x + p.omb1 * g;
  float vi = p.b2 * texelFetch(VOld, k).x + p.omb2 * g * g;
  m[k] = mi;
  v[k] = vi;
  param[k] = w - p.lr * (mi / p.bc1) / (sqrt(vi) / sqrt(p.bc2) + p.eps);
}
