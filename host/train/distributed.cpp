#include "host/train/distributed.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>

#ifdef VKDBA_HAVE_MPI
#include <mpi.h>
#endif

namespace vkdba::dist {

namespace {

Comm g_world, g_self;
#ifdef VKDBA_HAVE_MPI
bool g_started = false;
#endif

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

int env_int(const char* name) {
  const char* v = std::getenv(name);
  if (!v || !*v) return -1;
  char* end = nullptr;
  const long x = std::strtol(v, &end, 10);
  return end && *end == 0 && x >= 0 ? static_cast<int>(x) : -1;
}

}  // namespace

const Comm& Comm::world() { return g_world; }
const Comm& Comm::self() { return g_self; }

bool built_with_mpi() {
#ifdef VKDBA_HAVE_MPI
  return true;
#else
  return false;
#endif
}

int launcher_size(std::string* variable) {
  // SLURM_NTASKS is the job's, also seen by a batch script that was not started by srun; it
  // counts only inside a job step (SLURM_STEP_ID set).
  const bool in_step = std::getenv("SLURM_STEP_ID") != nullptr;
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE", "SLURM_STEP_NUM_TASKS", "SLURM_NTASKS"}) {
    if (std::strcmp(v, "SLURM_NTASKS") == 0 && !in_step) continue;
    const int n = env_int(v);
    if (n > 0) {
      if (variable) *variable = v;
      return n;
    }
  }
  return 0;
}

#ifdef VKDBA_HAVE_MPI
static int launcher_local_rank() {
  for (const char* v : {"OMPI_COMM_WORLD_LOCAL_RANK", "MPI_LOCALRANKID", "SLURM_LOCALID"})
    if (const int r = env_int(v); r >= 0) return r;
  return 0;
}
#endif

void init(int* argc, char*** argv) {
  std::string var;
  const int n = launcher_size(&var);
#ifdef VKDBA_HAVE_MPI
  if (n == 0 || g_started) return;
  int provided = 0;
  // Only the main thread calls MPI (the loader's threads never do).
  MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
  // Errors come back as codes so that they can be reported with the rank.
  MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
  g_started = true;
  MPI_Comm_rank(MPI_COMM_WORLD, &g_world.rank);
  MPI_Comm_size(MPI_COMM_WORLD, &g_world.size);
  g_world.local_rank = launcher_local_rank();
#else
  (void)argc;
  (void)argv;
  if (n > 1)
    fail("this vkdba was built without MPI (VKDBA_MPI=OFF), but was started as one of ", n, " ranks (", var, "=", n,
         "): install libopenmpi-dev and openmpi-bin and build again, or run one process");
#endif
}

void finalize() {
#ifdef VKDBA_HAVE_MPI
  if (g_started) MPI_Finalize();
  g_started = false;
  g_world = Comm{};
#endif
}

DeviceOptions device_options(const Comm& c) {
  DeviceOptions o;
  o.nth = c.local_rank;  // VKDBA_DEVICE, when set, wins (Device reads it first)
  return o;
}

#ifdef VKDBA_HAVE_MPI
static void check(int rc, const char* what) {
  if (rc == MPI_SUCCESS) return;
  char text[MPI_MAX_ERROR_STRING];
  int len = 0;
  MPI_Error_string(rc, text, &len);
  fail(what, " failed on rank ", g_world.rank, " of ", g_world.size, ": ", std::string(text, static_cast<size_t>(len)));
}

// MPI counts are ints: large arrays go in pieces.
template <class T, class F>
static void in_pieces(T* data, size_t n, F&& f) {
  const size_t max = size_t{1} << 30;
  for (size_t i = 0; i < n; i += max) f(data + i, static_cast<int>(std::min(max, n - i)));
}
#endif

void allreduce_sum(const Comm& c, float* data, size_t n) {
  if (c.size == 1) return;
#ifdef VKDBA_HAVE_MPI
  in_pieces(data, n, [](float* p, int k) {
    check(MPI_Allreduce(MPI_IN_PLACE, p, k, MPI_FLOAT, MPI_SUM, MPI_COMM_WORLD), "MPI_Allreduce");
  });
#else
  (void)data, (void)n;
#endif
}

void allreduce_sum(const Comm& c, double* data, size_t n) {
  if (c.size == 1) return;
#ifdef VKDBA_HAVE_MPI
  in_pieces(data, n, [](double* p, int k) {
    check(MPI_Allreduce(MPI_IN_PLACE, p, k, MPI_DOUBLE, MPI_SUM, MPI_COMM_WORLD), "MPI_Allreduce");
  });
#else
  (void)data, (void)n;
#endif
}

void broadcast(const Comm& c, float* data, size_t n) {
  if (c.size == 1) return;
#ifdef VKDBA_HAVE_MPI
  in_pieces(data, n, [](float* p, int k) { check(MPI_Bcast(p, k, MPI_FLOAT, 0, MPI_COMM_WORLD), "MPI_Bcast"); });
#else
  (void)data, (void)n;
#endif
}

void broadcast(const Comm& c, double* data, size_t n) {
  if (c.size == 1) return;
#ifdef VKDBA_HAVE_MPI
  in_pieces(data, n, [](double* p, int k) { check(MPI_Bcast(p, k, MPI_DOUBLE, 0, MPI_COMM_WORLD), "MPI_Bcast"); });
#else
  (void)data, (void)n;
#endif
}

void barrier(const Comm& c) {
  if (c.size == 1) return;
#ifdef VKDBA_HAVE_MPI
  check(MPI_Barrier(MPI_COMM_WORLD), "MPI_Barrier");
#endif
}

void abort_job(const Comm& c, const std::string& message, int code) {
  std::fprintf(stderr, "vkdba: rank %d of %d: %s\n", c.rank, c.size, message.c_str());
  std::fflush(stderr);
#ifdef VKDBA_HAVE_MPI
  if (g_started) MPI_Abort(MPI_COMM_WORLD, code);
#endif
  std::exit(code);
}

std::vector<Bucket> plan_buckets(const graph::Executor& ex, const graph::ParamStore& params, uint64_t bucket_bytes) {
  const graph::Graph& g = ex.graph();
  const int N = static_cast<int>(g.nodes().size());
  // The last step that writes each parameter's gradient.
  std::vector<int> ready(params.size(), N);
  for (int i = 0; i < N; ++i) {
    if (!ex.runs_backward(i)) continue;
    for (graph::Value v : g.nodes()[i].ins) {
      const graph::ValueDesc& d = g.desc(v);
      if (d.kind == graph::ValueKind::Param && d.requires_grad)
        ready[static_cast<size_t>(d.param)] = std::max(ready[static_cast<size_t>(d.param)], 2 * N - 1 - i);
    }
  }
  // Trainable entries in arena order; each bucket extends over the padding to the next entry.
  std::vector<int> order;
  for (size_t i = 0; i < params.size(); ++i)
    if (params.entry(static_cast<int>(i)).trainable) order.push_back(static_cast<int>(i));
  std::sort(order.begin(), order.end(), [&](int a, int b) { return params.entry(a).offset < params.entry(b).offset; });
  const int64_t limit = std::max<int64_t>(64, static_cast<int64_t>(bucket_bytes / 4));
  std::vector<Bucket> out;
  for (int e : order) {
    const int64_t off = params.entry(e).offset, n = (shape_numel(params.entry(e).shape) + 63) / 64 * 64;
    if (out.empty() || (off > out.back().begin && off + n - out.back().begin > limit)) out.push_back({off, off, N});
    out.back().ready_step = std::max(out.back().ready_step, ready[static_cast<size_t>(e)]);
  }
  for (size_t k = 0; k < out.size(); ++k) out[k].end = k + 1 < out.size() ? out[k + 1].begin : params.trainable_elems();
  if (!out.empty()) out.front().begin = 0;
  std::stable_sort(out.begin(), out.end(), [](const Bucket& a, const Bucket& b) { return a.ready_step < b.ready_step; });
  return out;
}

GradientReducer::GradientReducer(graph::Executor& ex, const graph::ParamStore& params, const Comm& c,
                                 uint64_t bucket_bytes)
    : ex_(ex), params_(params), comm_(c), buckets_(plan_buckets(ex, params, bucket_bytes)) {}

// Sums the bucket across ranks and divides by their count. Host-visible memory is reduced in
// place; otherwise through a host copy (each copy waits for the queue).
static double reduce_bucket(const Comm& c, const Tensor& grads, const Bucket& b) {
  const Tensor t = grads.view(b.begin, {b.end - b.begin});
  const float inv = 1.0f / static_cast<float>(c.size);
  const auto t0 = Clock::now();
  double ms = 0;
  if (void* base = t.buf->mapped()) {
    float* p = reinterpret_cast<float*>(static_cast<char*>(base) + t.offset);
    allreduce_sum(c, p, static_cast<size_t>(t.numel()));
    ms = ms_since(t0);
    for (int64_t i = 0; i < t.numel(); ++i) p[i] *= inv;
  } else {
    std::vector<float> h = t.download();
    const auto t1 = Clock::now();
    allreduce_sum(c, h.data(), h.size());
    ms = ms_since(t1);
    for (float& x : h) x *= inv;
    t.upload(h);
  }
  return ms;
}

void GradientReducer::run_step(Recorder& rec, const std::function<void()>& after_forward) {
  const int steps = ex_.steps(), N = steps / 2;
  // The pieces: forward, then one per distinct ready step, then the rest of backward.
  std::vector<std::pair<int, size_t>> marks;  // (last step recorded, mark)
  int next = 0;
  auto record_to = [&](int last) {
    if (last < next) return;
    ex_.record_steps(rec, next, last);
    next = last + 1;
    marks.push_back({last, rec.flush()});
  };
  record_to(N - 1);
  for (const Bucket& b : buckets_) record_to(b.ready_step);
  record_to(steps - 1);
  auto mark_of = [&](int step) {
    for (auto& [last, m] : marks)
      if (last >= step) return m;
    return marks.back().second;
  };
  rec.wait(mark_of(N - 1));
  if (after_forward) after_forward();
  wait_ms_ = 0;
  overlapped_ = 0;
  for (const Bucket& b : buckets_) {
    rec.wait(mark_of(b.ready_step));
    overlapped_ += !rec.finished(marks.back().second);
    wait_ms_ += reduce_bucket(comm_, params_.grads(), b);
  }
  rec.run();
}

double average(const Comm& c, const Tensor& t) {
  if (c.size == 1 || !t.defined()) return 0;
  std::vector<float> h = t.download();
  const auto t0 = Clock::now();
  allreduce_sum(c, h.data(), h.size());
  const double ms = ms_since(t0);
  const float inv = 1.0f / static_cast<float>(c.size);
  for (float& x : h) x *= inv;
  t.upload(h);
  return ms;
}

}  // namespace vkdba::dist
