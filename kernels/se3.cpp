#include "kernels/se3.h"

namespace vkdba::ops {

namespace {

// Number of poses in a [..., 4, 4] tensor, or of vectors in a [..., 6] one.
int64_t count(const char* op, const Tensor& t, int64_t rows, int64_t cols) {
  bool ok = rows == 0 ? (t.rank() >= 1 && t.dim(-1) == cols)
                      : (t.rank() >= 2 && t.dim(-1) == cols && t.dim(-2) == rows);
  if (!ok) fail(op, ": tensor ", t.describe(), " must have shape [...,", rows ? std::to_string(rows) + "," : "", cols, "]");
  return t.numel() / (rows ? rows * cols : cols);
}
void same_count(const char* op, const Tensor& a, int64_t na, const Tensor& b, int64_t nb) {
  if (na != nb) fail(op, ": tensors ", a.describe(), " and ", b.describe(), " hold different numbers of poses");
}

enum Op : uint32_t { kExp = 0, kExpB, kVec, kVecB, kCompose, kComposeB, kInverse, kInverseB };

void run(Recorder& rec, Op op, int64_t n, std::vector<Arg> args) {
  const uint32_t wg = 64;
  rec.dispatch("se3_ops", args, static_cast<uint32_t>(n), groups_1d(rec.device(), n, wg), {wg, op},
               {300.0 * n, 200.0 * n, std::to_string(n) + " poses"});
}

}  // namespace

void se3_exp_forward(Recorder& rec, const Tensor& xi, const Tensor& T) {
  int64_t n = count("se3_exp_forward", xi, 0, 6);
  same_count("se3_exp_forward", xi, n, T, count("se3_exp_forward", T, 4, 4));
  run(rec, kExp, n, {in(xi), in(xi), out(T), out(T), out(T)});
}

void se3_exp_backward(Recorder& rec, const Tensor& xi, const Tensor& gT, const Tensor& gxi) {
  int64_t n = count("se3_exp_backward", xi, 0, 6);
  same_count("se3_exp_backward", xi, n, gT, count("se3_exp_backward", gT, 4, 4));
  same_count("se3_exp_backward", xi, n, gxi, count("se3_exp_backward", gxi, 0, 6));
  run(rec, kExpB, n, {in(xi), in(gT), inout(gxi), inout(gxi), inout(gxi)});
}

void pose_vec_forward(Recorder& rec, const Tensor& p, const Tensor& T) {
  int64_t n = count("pose_vec_forward", p, 0, 6);
  same_count("pose_vec_forward", p, n, T, count("pose_vec_forward", T, 4, 4));
  run(rec, kVec, n, {in(p), in(p), out(T), out(T), out(T)});
}

void pose_vec_backward(Recorder& rec, const Tensor& p, const Tensor& gT, const Tensor& gp) {
  int64_t n = count("pose_vec_backward", p, 0, 6);
  same_count("pose_vec_backward", p, n, gT, count("pose_vec_backward", gT, 4, 4));
  same_count("pose_vec_backward", p, n, gp, count("pose_vec_backward", gp, 0, 6));
  run(rec, kVecB, n, {in(p), in(gT), inout(gp), inout(gp), inout(gp)});
}

void se3_compose_forward(Recorder& rec, const Tensor& A, const Tensor& B, const Tensor& C) {
  const char* op = "se3_compose_forward";
  int64_t n = count(op, A, 4, 4);
  same_count(op, A, n, B, count(op, B, 4, 4));
  same_count(op, A, n, C, count(op, C, 4, 4));
  run(rec, kCompose, n, {in(A), in(B), out(C), out(C), out(C)});
}

void se3_compose_backward(Recorder& rec, const Tensor& A, const Tensor& B, const Tensor& gC, const Tensor& gA,
                          const Tensor& gB) {
  const char* op = "se3_compose_backward";
  int64_t n = count(op, A, 4, 4);
  for (const Tensor* t : {&B, &gC, &gA, &gB}) same_count(op, A, n, *t, count(op, *t, 4, 4));
  run(rec, kComposeB, n, {in(A), in(B), in(gC), inout(gA), inout(gB)});
}

void se3_inverse_forward(Recorder& rec, const Tensor& A, const Tensor& Ainv) {
  const char* op = "se3_inverse_forward";
  int64_t n = count(op, A, 4, 4);
  same_count(op, A, n, Ainv, count(op, Ainv, 4, 4));
  run(rec, kInverse, n, {in(A), in(A), out(Ainv), out(Ainv), out(Ainv)});
}

void se3_inverse_backward(Recorder& rec, const Tensor& A, const Tensor& gAinv, const Tensor& gA) {
  const char* op = "se3_inverse_backward";
  int64_t n = count(op, A, 4, 4);
  same_count(op, A, n, gAinv, count(op, gAinv, 4, 4));
  same_count(op, A, n, gA, count(op, gA, 4, 4));
  run(rec, kInverseB, n, {in(A), in(gAinv), inout(gA), inout(gA), inout(gA)});
}

}  // namespace vkdba::ops
