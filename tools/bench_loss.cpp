// Times the whole self-supervised loss of one training step, forward + backward:
// 4 scales x (upsample depth to the input size, warp 2 source views, L1+SSIM photometric loss
// with auto-masking and the per-pixel minimum, Monodepth2-style) + edge-aware smoothness at each
// scale, batch 4. Gradients reach the depth at every scale, the disparity at every scale and
// the poses. tools/bench_loss_torch.py is the same computation in PyTorch.
//   bench_loss [--size 192x640] [--batch 4] [--reps 7] [--cpu-time] [--profile] [--fused | --compare] [--run N]
// Figures: median over reps after one warm-up (pipelines compiled). --cpu-time reports process
// CPU time / 2 (for a machine shared with others); --profile prints per-kernel device times.
// --fused times the fused warp + photometric kernels (kernels/warp_photometric) instead of
// warp_forward + photometric_loss_forward; --compare times both, alternating rep by rep in one
// process; --run sets the fused forward's pixels per invocation (0: by device).
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "kernels/photometric.h"
#include "kernels/resample.h"
#include "kernels/se3.h"
#include "kernels/smoothness.h"
#include "kernels/warp.h"
#include "kernels/warp_photometric.h"

using namespace vkdba;

namespace {

double cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}
double wall_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::vector<float> random_floats(int64_t n, uint64_t seed, float lo, float hi) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> d(lo, hi);
  std::vector<float> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

constexpr int kScales = 4, kSources = 2, kC = 3;

struct Setup {
  int B, H, W;
  Tensor target, K, pose, gpose, loss;
  std::vector<Tensor> sources, depth, gdepth, disp, gdisp, image;  // per source / per scale
  std::vector<std::vector<Tensor>> warped, gwarped;                 // [scale][source]
  std::vector<Tensor> masks;                                        // [scale] packed [S, stride]
  Tensor depth_full, gdepth_full;
  std::vector<ops::PhotometricLossState> pstate;
  std::vector<ops::WarpPhotometricLossState> fstate;
  std::vector<ops::SmoothnessState> sstate;
};

Setup make_setup(Device& dev, int B, int H, int W) {
  Setup s{B, H, W};
  const int64_t img = int64_t(B) * kC * H * W, n = int64_t(B) * H * W, stride = (n + 63) / 64 * 64;
  s.target = make_tensor(dev, {B, kC, H, W}, "target", random_floats(img, 1, 0, 1));
  for (int j = 0; j < kSources; ++j)
    s.sources.push_back(make_tensor(dev, {B, kC, H, W}, "source", random_floats(img, 2 + j, 0, 1)));
  std::vector<float> K;
  for (int b = 0; b < B; ++b) {
    std::vector<float> k = {0.58f * W, 0, 0.5f * W - 0.5f, 0, 1.92f * H, 0.5f * H - 0.5f, 0, 0, 1};
    K.insert(K.end(), k.begin(), k.end());
  }
  s.K = make_tensor(dev, {B, 3, 3}, "K", K);
  Tensor pv = make_tensor(dev, {B, kSources, 6}, "posevec", random_floats(B * kSources * 6, 4, -1, 1));
  s.pose = make_tensor(dev, {B, kSources, 4, 4}, "pose");
  s.gpose = make_tensor(dev, {B, kSources, 4, 4}, "gpose");
  s.loss = make_tensor(dev, {1}, "loss");
  Recorder rec(dev);
  ops::pose_vec_forward(rec, pv, s.pose);
  rec.run();
  s.depth_full = make_tensor(dev, {B, 1, H, W}, "depth_full");
  s.gdepth_full = make_tensor(dev, {B, 1, H, W}, "gdepth_full");
  for (int i = 0; i < kScales; ++i) {
    int h = H >> i, w = W >> i;
    s.depth.push_back(make_tensor(dev, {B, 1, h, w}, "depth", random_floats(B * h * w, 10 + i, 5, 30)));
    s.gdepth.push_back(make_tensor(dev, {B, 1, h, w}, "gdepth"));
    s.disp.push_back(make_tensor(dev, {B, 1, h, w}, "disp", random_floats(B * h * w, 20 + i, 0.01f, 0.3f)));
    s.gdisp.push_back(make_tensor(dev, {B, 1, h, w}, "gdisp"));
    s.image.push_back(make_tensor(dev, {B, kC, h, w}, "image", random_floats(B * kC * h * w, 30 + i, 0, 1)));
    std::vector<Tensor> wv, gv;
    for (int j = 0; j < kSources; ++j) {
      wv.push_back(make_tensor(dev, {B, kC, H, W}, "warped"));
      gv.push_back(make_tensor(dev, {B, kC, H, W}, "gwarped"));
    }
    s.warped.push_back(wv);
    s.gwarped.push_back(gv);
    s.masks.push_back(make_tensor(dev, {kSources, stride}, "masks"));
  }
  s.pstate.resize(kScales);
  s.fstate.resize(kScales);
  s.sstate.resize(kScales);
  return s;
}

// One training step's loss, forward and backward, recorded into rec.
void record_step(Recorder& rec, Setup& s, Arena& arena, bool fused, int run) {
  const ops::WarpPhotometricParams fp{{}, 0.85f, run};
  const int64_t n = int64_t(s.B) * s.H * s.W, stride = (n + 63) / 64 * 64;
  ops::PhotometricLossOptions po;
  po.reduce = ops::SourceReduce::Min;
  po.automask = true;
  po.use_valid_mask = false;
  po.identity_noise = 1e-5f;
  po.weight = 1.0f / kScales;
  std::vector<Tensor> depth_at(kScales);
  for (int i = 0; i < kScales; ++i) {
    Tensor d = s.depth[i];
    if (i > 0) {
      d = arena.alloc({s.B, 1, s.H, s.W}, "depth_up");
      ops::resample_forward(rec, ops::Resample::Bilinear, s.depth[i], d);
    }
    depth_at[i] = d;
    po.accumulate = i > 0;
    if (fused) {
      ops::warp_photometric_loss_forward(rec, s.target, s.sources, d, s.pose, s.K, fp, po, s.loss, s.fstate[i]);
      ops::smoothness_forward(rec, s.disp[i], s.image[i], ops::smoothness_weight(i, 1e-3f) / kScales, s.loss, true,
                              s.sstate[i]);
      continue;
    }
    std::vector<Tensor> masks;
    for (int j = 0; j < kSources; ++j) {
      masks.push_back(s.masks[i].view(j * stride, {s.B, 1, s.H, s.W}));
      ops::warp_forward(rec, s.sources[j], d, s.pose, j, s.K, s.warped[i][j], masks[j]);
    }
    ops::photometric_loss_forward(rec, s.target, s.warped[i], masks, s.sources, po, s.loss, s.pstate[i]);
    ops::smoothness_forward(rec, s.disp[i], s.image[i], ops::smoothness_weight(i, 1e-3f) / kScales, s.loss, true,
                            s.sstate[i]);
  }
  // Backward: gradients zeroed once, then accumulated.
  rec.fill_zero(s.gpose);
  for (int i = 0; i < kScales; ++i) {
    if (!fused)
      for (auto& g : s.gwarped[i]) rec.fill_zero(g);
    rec.fill_zero(s.gdepth[i]);
    rec.fill_zero(s.gdisp[i]);
  }
  for (int i = 0; i < kScales; ++i) {
    Tensor gd = s.gdepth[i];
    if (i > 0) {
      gd = arena.alloc({s.B, 1, s.H, s.W}, "gdepth_up");
      rec.fill_zero(gd);
    }
    if (fused) {
      ops::warp_photometric_loss_backward(rec, s.target, s.sources, depth_at[i], s.pose, s.K, fp, po, s.fstate[i], {},
                                          gd, s.gpose, &arena);
    } else {
      ops::photometric_loss_backward(rec, s.target, s.warped[i], po, s.pstate[i], s.gwarped[i], &arena);
      for (int j = 0; j < kSources; ++j)
        ops::warp_backward(rec, s.sources[j], depth_at[i], s.pose, j, s.K, s.gwarped[i][j], {}, gd, s.gpose, {},
                           &arena);
    }
    if (i > 0) ops::resample_backward(rec, ops::Resample::Bilinear, gd, s.gdepth[i]);
    ops::smoothness_backward(rec, s.disp[i], s.image[i], ops::smoothness_weight(i, 1e-3f) / kScales, s.sstate[i],
                             s.gdisp[i], &arena);
  }
}

}  // namespace

int main(int argc, char** argv) {
  int B = 4, H = 192, W = 640, reps = 7, run = 0;
  bool cpu_time = false, profile = false;
  std::vector<bool> modes = {false};  // fused?
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "--size" && i + 1 < argc) std::sscanf(argv[++i], "%dx%d", &H, &W);
    else if (a == "--batch" && i + 1 < argc) B = std::atoi(argv[++i]);
    else if (a == "--reps" && i + 1 < argc) reps = std::atoi(argv[++i]);
    else if (a == "--run" && i + 1 < argc) run = std::atoi(argv[++i]);
    else if (a == "--cpu-time") cpu_time = true;
    else if (a == "--profile") profile = true;
    else if (a == "--fused") modes = {true};
    else if (a == "--compare") modes = {false, true};
    else {
      std::fprintf(stderr,
                   "usage: bench_loss [--size HxW] [--batch B] [--reps N] [--cpu-time] [--profile] [--fused | --compare] "
                   "[--run N]\n");
      return 2;
    }
  }
  try {
    Device dev;
    Setup s = make_setup(dev, B, H, W);
    Arena arena(dev, 64ull << 20, "bench.arena");
    std::vector<std::vector<double>> times(modes.size());
    std::vector<size_t> dispatches(modes.size());
    std::vector<float> loss(modes.size());
    // Modes alternate within each rep so that both see the same machine load.
    for (int r = 0; r <= reps; ++r)
      for (size_t m = 0; m < modes.size(); ++m) {
        arena.reset();
        double w0 = wall_seconds(), c0 = cpu_seconds();
        Recorder rec(dev);
        record_step(rec, s, arena, modes[m], run);
        rec.run();
        double dt = cpu_time ? (cpu_seconds() - c0) / 2 : wall_seconds() - w0;
        dispatches[m] = rec.dispatches();
        loss[m] = s.loss.download()[0];
        if (r > 0) times[m].push_back(dt * 1e3);  // r = 0 warms up (pipeline compilation)
      }
    for (size_t m = 0; m < modes.size(); ++m) {
      auto& t = times[m];
      std::sort(t.begin(), t.end());
      std::printf("loss fwd+bwd %dx%d batch %d, %d scales, %d sources, %s: median %.1f ms (%s, %d reps, min %.1f, "
                  "max %.1f), %zu dispatches, loss %.5f\n",
                  H, W, B, kScales, kSources, modes[m] ? "fused" : "unfused", t[t.size() / 2],
                  cpu_time ? "cpu/2" : "wall", reps, t.front(), t.back(), dispatches[m], loss[m]);
    }
    if (profile)
      for (size_t m = 0; m < modes.size(); ++m) {
        dev.profiler().clear();
        dev.set_profiling(true);
        arena.reset();
        Recorder rec(dev);
        record_step(rec, s, arena, modes[m], run);
        rec.run();
        dev.set_profiling(false);
        std::printf("%s:\n%s\n", modes[m] ? "fused" : "unfused", dev.profiler().table(30).c_str());
      }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_loss: %s\n", e.what());
    return 1;
  }
  return 0;
}
