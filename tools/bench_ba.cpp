// Times the BA layer: per step and for the whole multi-level layer, forward and backward, with
// the profiler's per-kernel table and peak device memory.
//   bench_ba [--size HxW] [--channels C] [--batch B] [--sources S] [--iterations N] [--levels L]
//            [--single-level HxW] [--repeat R]
// Default: the paper's sizes (192x640 input, features at 1/2, 1/4, 1/8, 64 channels, S = 2,
// batch 4, 3 levels x 6 steps). --single-level HxW times one level of that size instead (the
// size PyTorch's tools/bench_ba_torch.py runs).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "host/runtime/runtime.h"
#include "kernels/ba.h"
#include "kernels/ba_ref.h"

using namespace vkdba;

namespace {

std::vector<float> smooth(size_t n, int W, uint64_t seed) {
  std::vector<float> v(n);
  for (size_t i = 0; i < n; ++i) {
    const double x = static_cast<double>(i % W), y = static_cast<double>(i / W);
    v[i] = static_cast<float>(std::sin(0.37 * x + 0.11 * y + seed) + 0.5 * std::sin(0.05 * x - 0.29 * y + 2.0 * seed));
  }
  return v;
}

void parse_hw(const char* s, int& H, int& W) {
  if (std::sscanf(s, "%dx%d", &H, &W) != 2) fail("size '", s, "' is not HxW");
}

double now_ms() {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

}  // namespace

int main(int argc, char** argv) try {
  int H = 192, W = 640, C = 64, B = 4, S = 2, iters = 6, levels = 3, repeat = 2, sH = 0, sW = 0;
  for (int i = 1; i + 1 < argc; i += 2) {
    std::string a = argv[i];
    if (a == "--size") parse_hw(argv[i + 1], H, W);
    else if (a == "--channels") C = std::atoi(argv[i + 1]);
    else if (a == "--batch") B = std::atoi(argv[i + 1]);
    else if (a == "--sources") S = std::atoi(argv[i + 1]);
    else if (a == "--iterations") iters = std::atoi(argv[i + 1]);
    else if (a == "--levels") levels = std::atoi(argv[i + 1]);
    else if (a == "--repeat") repeat = std::atoi(argv[i + 1]);
    else if (a == "--single-level") parse_hw(argv[i + 1], sH, sW);
    else fail("unknown option ", a);
  }
  Device dev;
  BAOptions o;
  o.iterations = iters;
  o.levels = sH ? 1 : levels;
  std::vector<Tensor> ft, fs, mlp, gft, gfs, gmlp;
  const int inH = sH ? sH : H, inW = sW ? sW : W;
  for (int l = 0; l < o.levels; ++l) {
    const int h = sH ? sH : H >> (l + 1), w = sW ? sW : W >> (l + 1);
    auto a = smooth(static_cast<size_t>(B) * C * h * w, w, 1 + l), b = smooth(static_cast<size_t>(B) * S * C * h * w, w, 1 + l);
    for (size_t i = 0; i < b.size(); ++i) b[i] += 0.05f * std::sin(0.7f * i);
    ft.push_back(make_tensor(dev, {B, C, h, w}, "feat_t", a));
    fs.push_back(make_tensor(dev, {B, S, C, h, w}, "feat_s", b));
    auto P = ops::ba_mlp_init(C, 7 + l);
    mlp.push_back(make_tensor(dev, {static_cast<int64_t>(P.size())}, "mlp", std::vector<float>(P.begin(), P.end())));
    gft.push_back(make_tensor(dev, ft.back().shape, "gft"));
    gfs.push_back(make_tensor(dev, fs.back().shape, "gfs"));
    gmlp.push_back(make_tensor(dev, mlp.back().shape, "gmlp"));
  }
  std::vector<float> Dv(static_cast<size_t>(B) * inH * inW, 2.5f), Tv, Kv;
  for (int b = 0; b < B; ++b) {
    for (int s = 0; s < S; ++s) {
      float T[16] = {1, 0, 0, 0.05f * (s ? -1 : 1), 0, 1, 0, 0.01f, 0, 0, 1, 0.1f, 0, 0, 0, 1};
      Tv.insert(Tv.end(), T, T + 16);
    }
    float K[9] = {0.58f * inW, 0, 0.5f * inW, 0, 1.92f * inH, 0.5f * inH, 0, 0, 1};
    Kv.insert(Kv.end(), K, K + 9);
  }
  Tensor D = make_tensor(dev, {B, 1, inH, inW}, "D", Dv), T0 = make_tensor(dev, {B, S, 4, 4}, "T0", Tv);
  Tensor K = make_tensor(dev, {B, 3, 3}, "K", Kv);
  Tensor Dh = make_tensor(dev, D.shape, "D_hat"), Th = make_tensor(dev, T0.shape, "T_hat");
  Tensor gDh = make_tensor(dev, D.shape, "gDh", std::vector<float>(D.numel(), 1e-3f));
  Tensor gTh = make_tensor(dev, T0.shape, "gTh", std::vector<float>(T0.numel(), 1e-2f));
  Tensor gD = make_tensor(dev, D.shape, "gD"), gT0 = make_tensor(dev, T0.shape, "gT0");
  ops::BALayer layer(dev, o);
  double best_f = 1e30, best_b = 1e30;
  for (int r = 0; r <= repeat; ++r) {  // r = 0 warms the pipelines
    const bool last = r == repeat;
    dev.set_profiling(last);
    dev.profiler().clear();
    double t0 = now_ms();
    {
      Recorder rec(dev);
      layer.forward(rec, ft, fs, D, T0, K, mlp, Dh, Th);
      rec.run();
    }
    double t1 = now_ms();
    {
      Recorder rec(dev);
      layer.backward(rec, gDh, gTh, gft, gfs, gD, gT0, gmlp);
      rec.run();
    }
    double t2 = now_ms();
    if (r > 0 && !last) {
      best_f = std::min(best_f, t1 - t0);
      best_b = std::min(best_b, t2 - t1);
    }
    if (repeat == 1 && r == 1) best_f = t1 - t0, best_b = t2 - t1;
    if (last) {
      std::printf("%s", dev.profiler().table(30).c_str());
      std::printf("profiled run: forward %.1f ms, backward %.1f ms (timestamps on)\n", t1 - t0, t2 - t1);
    }
  }
  const int steps = o.levels * iters;
  std::printf("BA layer B=%d S=%d C=%d input %dx%d, %d level(s) x %d steps: forward %.1f ms (%.1f ms/step), "
              "backward %.1f ms (%.1f ms/step), fwd+bwd %.1f ms\n",
              B, S, C, inH, inW, o.levels, iters, best_f, best_f / steps, best_b, best_b / steps, best_f + best_b);
  std::printf("state kept for backward %.1f MiB; peak device memory %.1f MiB\n", layer.state_bytes() / 1048576.0,
              dev.peak_bytes_allocated() / 1048576.0);
  return 0;
} catch (const std::exception& e) {
  std::fprintf(stderr, "bench_ba: %s\n", e.what());
  return 1;
}
