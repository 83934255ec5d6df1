// The push-constant block shared by the BA layer's per-pixel kernels, from the one field list
// that kernels/ba.cpp's BALevelOp::Push expands too (ba_push_fields.h).
#ifndef VKDBA_BA_PUSH_GLSL
#define VKDBA_BA_PUSH_GLSL
layout(push_constant) uniform BAP {
#define BA_PUSH_FIELD(type, name) type name;
#include "ba_push_fields.h"
#undef BA_PUSH_FIELD
} p;
// Offsets into the per-batch totals of the accumulation pass: for each source 21 entries of the
// upper triangle of H_ss then 6 of g_s; then C sums of |r|; then count, sum of h_p, cost.
#define BA_K1 (27u * S + p.C + 3u)
#define BA_ABS (27u * S)
#define BA_CNT (27u * S + p.C)
#define BA_SUMH (27u * S + p.C + 1u)
#define BA_COST (27u * S + p.C + 2u)
#define BA_NP (2u + 6u * S)  // per-pixel terms: h, e, w[6S]
#endif
