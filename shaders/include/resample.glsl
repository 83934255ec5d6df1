// Source coordinates for resizing, shared by resample_fwd and resample_bwd so both agree
// bit for bit on which inputs an output reads.
#ifndef VKDBA_RESAMPLE_GLSL
#define VKDBA_RESAMPLE_GLSL

// Nearest: floor(o * I / O), exactly.
int nearest_src(int o, int I, int O) { return min((o * I) / O, I - 1); }

struct Taps {
  int i0, i1;
  float l;  // weight of i1
};
// Bilinear, align_corners=False (PyTorch): src = max(0, (o + 0.5) * (I / O) - 0.5).
Taps bilinear_taps(int o, int I, int O) {
  float scale = float(I) / float(O);
  float src = max(0.0, (float(o) + 0.5) * scale - 0.5);
  Taps t;
  t.i0 = min(int(src), I - 1);
  t.i1 = min(t.i0 + 1, I - 1);
  t.l = src - float(t.i0);
  return t;
}

#endif
