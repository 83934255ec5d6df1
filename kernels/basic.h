#pragma once
// The runtime's first kernels: fill, copy, elementwise and reductions.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

void fill(Recorder& rec, const Tensor& dst, float value);
void copy(Recorder& rec, const Tensor& src, const Tensor& dst);
// z = a*x + b*y (z may be y: an in-place axpy)
void axpby(Recorder& rec, float a, const Tensor& x, float b, const Tensor& y, const Tensor& z);
void mul(Recorder& rec, const Tensor& x, const Tensor& y, const Tensor& z);
void scale_shift(Recorder& rec, const Tensor& x, float a, float b, const Tensor& z);

enum class ReduceOp { Sum, Mean, Max };
// out[0] = reduction of all of x. `scratch` needs reduce_scratch_elems(x.numel()) elements;
// pass an undefined tensor to have one allocated.
void reduce(Recorder& rec, const Tensor& x, const Tensor& out, ReduceOp op, Tensor scratch = {});
int64_t reduce_scratch_elems(int64_t n);

}  // namespace vkdba::ops
