// Per-channel loops of the batch norm shaders (one workgroup per channel of an NCHW tensor).
// Include after the push constants `p`, which must hold N, C and HW.
shared float partial[256];  // one per subgroup (1024 invocations of subgroups of 4 or more)

// Sum over the workgroup, returned to every invocation.
float block_sum(float v) {
  v = subgroupAdd(v);
  if (subgroupElect()) partial[gl_SubgroupID] = v;
  barrier();
  float r = 0.0;
  for (uint s = 0; s < gl_NumSubgroups; ++s) r += partial[s];
  barrier();
  return r;
}

// A cursor over channel c's N*HW values, lane lid taking every wg-th: one loop over the
// flattened (n, pixel) range keeps every lane busy when the maps are small (2x6 maps, 256
// channels), and stepping (n, i) by the uniform (wg / HW, wg % HW) needs no per-element division.
struct Cursor { int n, i; };
Cursor first(int lid) { return Cursor(lid / p.HW, lid % p.HW); }
int index_of(Cursor k, int c) { return (k.n * p.C + c) * p.HW + k.i; }
void advance(inout Cursor k, int wg) {
  k.n += wg / p.HW;
  k.i += wg % p.HW;
  if (k.i >= p.HW) { k.i -= p.HW; ++k.n; }
}
