// Times every convolution shape of Monodepth2's networks (ResNet-18 encoder, U-Net depth
// decoder with reflection padding, disparity heads) forward, backward to the input and backward
// to the weight, and prints GFLOP/s per shape and the count-weighted totals.
//   bench_conv [--size 64x192|192x640] [--batch 4] [--reps 5] [--filter substring] [--cpu-time] [--min] [--profile]
// --cpu-time reports process CPU time / 2 instead of wall time (for a machine shared with others).
// --profile adds the per-kernel device-time table (timestamps add a little to every dispatch).
// Each figure is the median over `reps` timed runs after one warm-up run (pipelines compiled).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include <sys/resource.h>

#include "kernels/conv2d.h"

using namespace vkdba;

namespace {

struct Layer {
  const char* name;
  int count;      // how many convolutions of the network have this shape
  int C, K, k, s;
  int div;        // input resolution = image / div
  bool reflect;
};

// Monodepth2: ResNet-18 encoder (zero padding) and depth decoder (3x3 reflection-padded).
const Layer kLayers[] = {
    {"enc.conv1", 1, 3, 64, 7, 2, 1, false},
    {"enc.layer1", 4, 64, 64, 3, 1, 4, false},
    {"enc.layer2.down3x3", 1, 64, 128, 3, 2, 4, false},
    {"enc.layer2.down1x1", 1, 64, 128, 1, 2, 4, false},
    {"enc.layer2", 3, 128, 128, 3, 1, 8, false},
    {"enc.layer3.down3x3", 1, 128, 256, 3, 2, 8, false},
    {"enc.layer3.down1x1", 1, 128, 256, 1, 2, 8, false},
    {"enc.layer3", 3, 256, 256, 3, 1, 16, false},
    {"enc.layer4.down3x3", 1, 256, 512, 3, 2, 16, false},
    {"enc.layer4.down1x1", 1, 256, 512, 1, 2, 16, false},
    {"enc.layer4", 3, 512, 512, 3, 1, 32, false},
    {"dec.upconv4_0", 1, 512, 256, 3, 1, 32, true},
    {"dec.upconv4_1", 1, 512, 256, 3, 1, 16, true},
    {"dec.upconv3_0", 1, 256, 128, 3, 1, 16, true},
    {"dec.upconv3_1", 1, 256, 128, 3, 1, 8, true},
    {"dec.upconv2_0", 1, 128, 64, 3, 1, 8, true},
    {"dec.upconv2_1", 1, 128, 64, 3, 1, 4, true},
    {"dec.upconv1_0", 1, 64, 32, 3, 1, 4, true},
    {"dec.upconv1_1", 1, 96, 32, 3, 1, 2, true},
    {"dec.upconv0_0", 1, 32, 16, 3, 1, 2, true},
    {"dec.upconv0_1", 1, 16, 16, 3, 1, 1, true},
    {"dec.disp3", 1, 128, 1, 3, 1, 8, true},
    {"dec.disp2", 1, 64, 1, 3, 1, 4, true},
    {"dec.disp1", 1, 32, 1, 3, 1, 2, true},
    {"dec.disp0", 1, 16, 1, 3, 1, 1, true},
};

bool g_cpu_time = false, g_min = false, g_profile = false;

// Process CPU time (all threads) in ms: on a shared machine it measures the work done
// whatever else is running; divided by the 2 worker threads it estimates the unshared wall time.
double cpu_ms() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return (u.ru_utime.tv_sec + u.ru_stime.tv_sec) * 1e3 + (u.ru_utime.tv_usec + u.ru_stime.tv_usec) * 1e-3;
}

// The median, or with --min the fastest run (on a machine shared with other work the fastest
// run is the closest to the unshared time).
double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return g_min ? v.front() : v[v.size() / 2];
}

template <class F>
double time_ms(Device& dev, int reps, F&& record) {
  {
    Recorder warm(dev);
    record(warm);
    warm.run();
  }
  std::vector<double> t;
  for (int r = 0; r < reps; ++r) {
    Recorder rec(dev);
    record(rec);
    auto t0 = std::chrono::steady_clock::now();
    double c0 = cpu_ms();
    rec.run();
    if (g_cpu_time) t.push_back((cpu_ms() - c0) / 2);
    else t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  return median(t);
}

}  // namespace

int main(int argc, char** argv) {
  int H = 64, W = 192, N = 4, reps = 5;
  std::string filter;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) { std::fprintf(stderr, "%s needs a value\n", a.c_str()); std::exit(2); }
      return argv[++i];
    };
    if (a == "--size") {
      std::string v = next();
      if (std::sscanf(v.c_str(), "%dx%d", &H, &W) != 2) { std::fprintf(stderr, "bad --size %s\n", v.c_str()); return 2; }
    } else if (a == "--batch") N = std::atoi(next().c_str());
    else if (a == "--reps") reps = std::max(1, std::atoi(next().c_str()));
    else if (a == "--filter") filter = next();
    else if (a == "--cpu-time") g_cpu_time = true;
    else if (a == "--min") g_min = true;
    else if (a == "--profile") g_profile = true;
    else { std::fprintf(stderr, "usage: bench_conv [--size HxW] [--batch N] [--reps R] [--filter S] [--cpu-time] [--min] [--profile]\n"); return 2; }
  }
  try {
    Device dev;
    if (g_profile) dev.set_profiling(true);
    std::printf("conv benchmark %dx%d batch %d, %s of %d (%s ms, GFLOP/s)\n", H, W, N, g_min ? "min" : "median", reps,
                g_cpu_time ? "cpu/2" : "wall");
    std::printf("%-20s %3s %-26s %9s %7s %9s %7s %9s %7s\n", "layer", "n", "shape", "fwd", "GF/s", "bwd_in", "GF/s",
                "bwd_w", "GF/s");
    double tot[3] = {0, 0, 0}, totf = 0;
    for (const Layer& L : kLayers) {
      if (!filter.empty() && std::string(L.name).find(filter) == std::string::npos) continue;
      const int h = H / L.div, w = W / L.div;
      Tensor x = make_tensor(dev, {N, L.C, h, w}, "x"), wt = make_tensor(dev, {L.K, L.C, L.k, L.k}, "w");
      ops::Conv2dParams p{L.s, L.k / 2, L.reflect};
      Shape ys = ops::conv2d_output_shape(x.shape, wt.shape, p);
      Tensor y = make_tensor(dev, ys, "y"), dy = make_tensor(dev, ys, "dy"), dx = make_tensor(dev, x.shape, "dx");
      Tensor dw = make_tensor(dev, wt.shape, "dw");
      const double flops = 2.0 * shape_numel(ys) * L.C * L.k * L.k;
      double t[3];
      t[0] = time_ms(dev, reps, [&](Recorder& r) { ops::conv2d_forward(r, x, wt, Tensor{}, y, p); });
      t[1] = time_ms(dev, reps, [&](Recorder& r) { ops::conv2d_backward(r, x, wt, dy, dx, Tensor{}, Tensor{}, p); });
      t[2] = time_ms(dev, reps, [&](Recorder& r) { ops::conv2d_backward(r, x, wt, dy, Tensor{}, dw, Tensor{}, p); });
      char shape[64];
      std::snprintf(shape, sizeof shape, "%dx%dx%d->%d k%ds%d%s", L.C, h, w, L.K, L.k, L.s, L.reflect ? "r" : "");
      std::printf("%-20s %3d %-26s %9.2f %7.1f %9.2f %7.1f %9.2f %7.1f\n", L.name, L.count, shape, t[0],
                  flops / t[0] / 1e6, t[1], flops / t[1] / 1e6, t[2], flops / t[2] / 1e6);
      std::fflush(stdout);
      for (int j = 0; j < 3; ++j) tot[j] += L.count * t[j];
      totf += L.count * flops;
    }
    std::printf("%-20s %3s %-26s %9.1f %7.1f %9.1f %7.1f %9.1f %7.1f\n", "total (x count)", "", "", tot[0],
                totf / tot[0] / 1e6, tot[1], totf / tot[1] / 1e6, tot[2], totf / tot[2] / 1e6);
    if (g_profile) std::printf("%s", dev.profiler().table(1000).c_str());
    std::printf("total fwd+bwd %.1f ms, %.1f GFLOP/s\n", tot[0] + tot[1] + tot[2], 3 * totf / (tot[0] + tot[1] + tot[2]) / 1e6);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_conv: %s\n", e.what());
    return 1;
  }
  return 0;
}
