#pragma once
// Data-parallel training over MPI: one process (rank) per device, the same model on each, every
// rank a disjoint share of each global batch, gradients averaged by MPI_Allreduce so every rank
// takes the same Adam step. Built without MPI (VKDBA_MPI=OFF) the world is one process, and a
// launch as one of several ranks is refused.
//
// Only MPI_COMM_WORLD is used; a Comm is a view of it (world()) or of this process alone
// (self(), e.g. to resume a several-rank run in one process of an MPI job).
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "host/graph/graph.h"
#include "host/runtime/runtime.h"

namespace vkdba::dist {

struct Comm {
  int rank = 0, size = 1, local_rank = 0;
  bool root() const { return rank == 0; }
  static const Comm& world();  // after init(); one process until then
  static const Comm& self();
};

bool built_with_mpi();
// The world size a launcher (mpirun, srun) announces in this process's environment
// (OMPI_COMM_WORLD_SIZE, PMI_SIZE, PMIX_SIZE, SLURM_STEP_NUM_TASKS or, inside a job step,
// SLURM_NTASKS), and the variable that says it; 0 when no launcher started this process.
int launcher_size(std::string* variable = nullptr);
// Starts MPI when a launcher started this process (a plain start stays one process and never
// touches MPI). Without MPI, a launch of more than one rank fails naming the variable.
void init(int* argc, char*** argv);
void finalize();  // at a normal exit, after init()

// The device options for this rank: the local rank's device of the preferred type, unless
// VKDBA_DEVICE picks one.
DeviceOptions device_options(const Comm& c = Comm::world());

// Collectives over c (no-ops on one process). allreduce_* sum in place.
void allreduce_sum(const Comm& c, float* data, size_t n);
void allreduce_sum(const Comm& c, double* data, size_t n);
void broadcast(const Comm& c, float* data, size_t n);
void broadcast(const Comm& c, double* data, size_t n);
void barrier(const Comm& c);
// Prints "vkdba: rank r of N: message" and ends every rank of the job (MPI_Abort).
[[noreturn]] void abort_job(const Comm& c, const std::string& message, int code = 1);

// Rank 0 runs f first (e.g. generating a dataset the others then reuse), then the others.
template <class F>
auto root_first(const Comm& c, F&& f) {
  if (!c.root()) barrier(c);
  auto r = f();
  if (c.root()) barrier(c);
  return r;
}

// A contiguous range of the flat gradient tensor, reduced as one allreduce.
struct Bucket {
  int64_t begin = 0, end = 0;  // elements
  int ready_step = 0;          // the schedule step after which no node writes into it
};
// Buckets of at most bucket_bytes (a parameter larger than that is a bucket of its own) over the
// trainable prefix of the store, split at parameter boundaries, in the order backward finishes
// them. A parameter's gradient is final after the backward of its first reader in the forward
// order (backward runs the nodes in reverse); one no node writes is final at the fill that
// zeroes every gradient (step N).
std::vector<Bucket> plan_buckets(const graph::Executor& ex, const graph::ParamStore& params, uint64_t bucket_bytes);

// One step's forward and backward with the gradient averaged across ranks while backward runs:
// the recording is submitted in pieces, one after the last writer of each group of buckets, and
// each bucket is reduced as soon as its piece has finished, while the device runs the rest.
class GradientReducer {
 public:
  GradientReducer(graph::Executor& ex, const graph::ParamStore& params, const Comm& c, uint64_t bucket_bytes);
  // Records and runs the step into rec (all of it finished on return, gradients averaged).
  // after_forward runs once the forward has finished, before any bucket is reduced: a rank whose
  // loss is not finite stops there and names itself, instead of spreading NaN to every rank.
  void run_step(Recorder& rec, const std::function<void()>& after_forward = {});
  double wait_ms() const { return wait_ms_; }  // the last step's time in MPI_Allreduce
  // Of the last step's buckets, those whose allreduce started while backward was still running.
  int overlapped() const { return overlapped_; }
  const std::vector<Bucket>& buckets() const { return buckets_; }

 private:
  graph::Executor& ex_;
  const graph::ParamStore& params_;
  Comm comm_;
  std::vector<Bucket> buckets_;
  double wait_ms_ = 0;
  int overlapped_ = 0;
};

// The mean over ranks of t, in place (download, allreduce, upload where the memory is not
// host-visible). Returns the milliseconds spent in MPI.
double average(const Comm& c, const Tensor& t);

}  // namespace vkdba::dist
