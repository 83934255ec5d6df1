// Runtime micro-benchmark and self-check: dispatch overhead (1, 100, 1000 dispatches in one
// submit), memory bandwidth (shader copy through a texel buffer, through storage buffers, and
// vkCmdCopyBuffer) and a reduction. Prints the device, driver and subgroup size with the figures.
//
//   bench_runtime [--reps N] [--mib M] [--trace out.json] [--device NAME|INDEX]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "kernels/adam.h"
#include "kernels/basic.h"

using namespace vkdba;

static double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

template <class F>
static double time_ms(int reps, F&& f) {
  f();  // warm-up: pipelines compile on their first dispatch
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    auto a = std::chrono::steady_clock::now();
    f();
    t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - a).count());
  }
  return median(t);
}

int main(int argc, char** argv) {
  int reps = 7;
  int64_t mib = 64;
  std::string trace;
  DeviceOptions opts;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) { std::fprintf(stderr, "%s needs a value\n", a.c_str()); std::exit(2); }
      return argv[++i];
    };
    if (a == "--reps") reps = std::stoi(next());
    else if (a == "--mib") mib = std::stoll(next());
    else if (a == "--trace") trace = next();
    else if (a == "--device") opts.select = next();
    else {
      std::fprintf(stderr, "usage: bench_runtime [--reps N] [--mib M] [--trace out.json] [--device NAME|INDEX]\n");
      return a == "--help" || a == "-h" ? 0 : 2;
    }
  }
  try {
    Device dev(opts);
    const DeviceInfo& di = dev.info();
    std::printf("device: %s\ndriver: %s\nsubgroup size: %u, max shared memory %u B, storage binding limit %llu B\n",
                di.name.c_str(), di.driver.c_str(), di.subgroup_size, di.max_shared_bytes,
                static_cast<unsigned long long>(di.max_storage_range));

    // Self-check: a fill and a sum must agree with the host.
    {
      Tensor a = make_tensor(dev, {100003}, "check.a"), s = make_tensor(dev, {1}, "check.s");
      Recorder rec(dev);
      ops::fill(rec, a, 0.5f);
      ops::reduce(rec, a, s, ops::ReduceOp::Sum);
      rec.run();
      float got = s.download()[0];
      if (std::abs(got - 50001.5f) > 1.0f) {
        std::fprintf(stderr, "self-check FAILED: sum = %f, expected 50001.5\n", got);
        return 1;
      }
      std::printf("self-check: ok\n\n");
    }

    std::printf("%-44s %12s\n", "dispatch overhead (tiny fills, one submit)", "median ms");
    Tensor small = make_tensor(dev, {1000 * 64}, "small");
    double t1 = 0, t1000 = 0;
    for (int n : {1, 100, 1000}) {
      double ms = time_ms(reps, [&] {
        Recorder rec(dev);
        for (int i = 0; i < n; ++i) ops::fill(rec, small.view(64 * i, {64}), 1.0f);
        rec.run();
      });
      if (n == 1) t1 = ms;
      if (n == 1000) t1000 = ms;
      std::printf("  %5d dispatches, independent              %12.3f\n", n, ms);
    }
    double dep = time_ms(reps, [&] {
      Recorder rec(dev);
      for (int i = 0; i < 1000; ++i) ops::fill(rec, small.view(0, {64}), 1.0f);  // barrier between each
      rec.run();
    });
    std::printf("   1000 dispatches, each behind a barrier   %12.3f\n", dep);
    std::printf("  => %.1f us per dispatch; submit + wait %.3f ms\n\n", (t1000 - t1) * 1000.0 / 999.0, t1);

    const int64_t n = mib * (1 << 20) / 4;
    Tensor a = make_tensor(dev, {n}, "bw.a"), b = make_tensor(dev, {n}, "bw.b");
    const double bytes = 2.0 * n * 4;
    std::printf("%-44s %12s %10s\n", "bandwidth", "median ms", "GB/s");
    double tc = time_ms(reps, [&] { Recorder r(dev); ops::copy(r, a, b); r.run(); });
    std::printf("  %-42s %12.3f %10.2f\n", ("shader copy, texel reads, " + std::to_string(mib) + " MiB").c_str(), tc, bytes / tc * 1e-6);
    double ts = time_ms(reps, [&] { Recorder r(dev); ops::scale_shift(r, a, 1.0f, 0.0f, b); r.run(); });
    std::printf("  %-42s %12.3f %10.2f\n", "scale_shift a*x+b (eltwise, texel reads)", ts, bytes / ts * 1e-6);
    double tv = time_ms(reps, [&] { Recorder r(dev); r.copy(a, b); r.run(); });
    std::printf("  %-42s %12.3f %10.2f\n", "vkCmdCopyBuffer", tv, bytes / tv * 1e-6);
    Tensor s = make_tensor(dev, {1}, "bw.sum"), scratch = make_tensor(dev, {ops::reduce_scratch_elems(n)}, "bw.scratch");
    double tr = time_ms(reps, [&] { Recorder r(dev); ops::reduce(r, a, s, ops::ReduceOp::Sum, scratch); r.run(); });
    std::printf("  %-42s %12.3f %10.2f\n", "sum reduction (read only)", tr, n * 4.0 / tr * 1e-6);
    // The optimiser's step: parameters, moments and gradients of n values, 4 streams read, 3 written.
    {
      Tensor g = make_tensor(dev, {n}, "bw.grad"), m = make_tensor(dev, {n}, "bw.m"), v = make_tensor(dev, {n}, "bw.v");
      double ta = time_ms(reps, [&] { Recorder r(dev); ops::adam_step(r, a, g, m, v, 1, {}); r.run(); });
      std::printf("  %-42s %12.3f %10.2f\n", "adam step (4 streams read, 3 written)", ta, 7.0 * n * 4 / ta * 1e-6);
    }

    if (!trace.empty() && di.timestamps) {
      dev.set_profiling(true);
      dev.profiler().clear();
      Recorder r(dev);
      ops::copy(r, a, b);
      ops::scale_shift(r, a, 2.0f, 1.0f, b);
      ops::reduce(r, b, s, ops::ReduceOp::Sum, scratch);
      for (int i = 0; i < 20; ++i) ops::fill(r, small.view(64 * i, {64}), 1.0f);
      r.run();
      std::printf("\nprofile:\n%s", dev.profiler().table().c_str());
      dev.profiler().write_chrome_trace(trace);
      std::printf("trace written to %s\n", trace.c_str());
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_runtime: %s\n", e.what());
    return 1;
  }
  return 0;
}
