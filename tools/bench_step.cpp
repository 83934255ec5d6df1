// Times the training step of a preset on random frames, as tools/bench_step_torch.py does for
// its PyTorch peer: the whole graph forward and backward, then the gradient norm and Adam, each
// a submit-and-wait like `vkdba train`, without the data loader. Needs no dataset.
//   bench_step [--preset cpu|paper|tiny] [--batch N] [--ba off|on|prior] [--steps N] [--profile-step K]
//              [--trace FILE] [--replay on|off]
// --replay on records the forward and backward once and resubmits it every step (the gradient
// norm and Adam, whose step count is a push constant, are recorded each step); the profiled
// step is recorded anew.
// Prints the median and minimum over steps 2..N (the first builds the pipelines) and, with
// --profile-step, the per-kernel table of that step (the profile mode follows
// $VKDBA_PROFILE_MODE: serial or bracket) and optionally its Chrome trace.
#include <algorithm>
#include <chrono>
#include <memory>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "host/model/model.h"
#include "host/runtime/profiler.h"
#include "kernels/adam.h"
#include "kernels/gradnorm.h"

using namespace vkdba;

namespace {

// Frames in [0, 1] (uniform, like the PyTorch peer's torch.rand), laid out as the graph wants.
model::StepInputs random_inputs(const model::ModelConfig& cfg, uint32_t seed) {
  const int B = cfg.batch, H = cfg.height, W = cfg.width, S = cfg.sources;
  const size_t plane = size_t(3) * H * W;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  auto image = [&] {
    std::vector<float> v(size_t(B) * plane);
    for (auto& x : v) x = u(rng);
    return v;
  };
  model::StepInputs in;
  in.target = image();
  for (int s = 0; s < S; ++s) in.sources.push_back(image());
  auto append_norm = [&](std::vector<float>& dst, const std::vector<float>& src, int b) {
    for (size_t i = 0; i < plane; ++i) dst.push_back((src[b * plane + i] - model::kImageMean) / model::kImageStd);
  };
  for (int b = 0; b < B; ++b) {
    // The frames input holds the target alone without BA, the target and its sources with it.
    for (int f = 0; f <= (cfg.ba == model::BAMode::Off ? 0 : S); ++f)
      append_norm(in.frames, f == 0 ? in.target : in.sources[f - 1], b);
    for (int s = 0; s < S; ++s) {
      append_norm(in.pairs, in.target, b);
      append_norm(in.pairs, in.sources[s], b);
    }
    const float K[9] = {0.58f * W, 0, 0.5f * W, 0, 1.92f * H, 0.5f * H, 0, 0, 1};
    in.K.insert(in.K.end(), K, K + 9);
  }
  return in;
}

int run(int argc, char** argv) {
  std::string preset = "cpu", ba = "prior", trace, replay = "off";
  int batch = 0, steps = 6, profile_step = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (i + 1 >= argc) fail("bench_step: ", a, " needs a value");
    const std::string v = argv[++i];
    if (a == "--preset") preset = v;
    else if (a == "--batch") batch = std::stoi(v);
    else if (a == "--ba") ba = v;
    else if (a == "--steps") steps = std::max(2, std::stoi(v));
    else if (a == "--profile-step") profile_step = std::stoi(v);
    else if (a == "--trace") trace = v;
    else if (a == "--replay" && (v == "on" || v == "off")) replay = v;
    else fail("bench_step: unknown option or value ", a, " ", v,
              " (--preset, --batch, --ba, --steps, --profile-step, --trace, --replay on|off)");
  }
  model::ModelConfig cfg = model::preset_config(preset);
  cfg.ba = model::parse_ba_mode(ba);
  if (batch > 0) cfg.batch = batch;
  Device dev;
  graph::ParamStore params;
  model::TrainModel m(dev, params, cfg);
  m.upload(random_inputs(cfg, 1));
  const int64_t n = params.trainable_elems();
  Tensor norm = make_tensor(dev, {4}, "grad_norm.result");
  std::vector<double> ms;
  double loss = 0;
  std::unique_ptr<Recorder> recorded;  // --replay on: the forward and backward, recorded once
  for (int step = 1; step <= steps; ++step) {
    const bool prof = step == profile_step;
    if (prof) {
      dev.profiler().clear();
      dev.set_profiling(true);
    }
    const auto t0 = std::chrono::steady_clock::now();
    auto record = [&](Recorder& rec) {
      m.executor().record(rec);
      rec.run();
    };
    if (replay == "on" && !prof) {
      if (!recorded) {
        RecorderOptions o;
        o.replayable = true;
        recorded = std::make_unique<Recorder>(dev, o);
        record(*recorded);
      } else {
        recorded->replay();
      }
    } else {
      Recorder rec(dev);
      record(rec);
      recorded.reset();  // a new recording may place the step's temporaries anew: record again
    }
    {
      Recorder rec(dev);
      ops::grad_norm(rec, params.grads().view(0, {n}), norm);
      ops::AdamParams ap;
      ops::adam_step(rec, params.values().view(0, {n}), params.grads().view(0, {n}), params.adam_m().view(0, {n}),
                     params.adam_v().view(0, {n}), step, ap);
      rec.run();
    }
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    loss = m.executor().tensor(m.terms.back().second).download()[0];
    if (prof) {
      dev.set_profiling(false);
      std::printf("%s", dev.profiler().table(60).c_str());
      if (!trace.empty()) dev.profiler().write_chrome_trace(trace);
    }
  }
  std::vector<double> timed(ms.begin() + 1, ms.end());
  std::sort(timed.begin(), timed.end());
  std::printf("vkdba step %s %dx%d batch %d, BA %s, replay %s: median %.1f ms (min %.1f) over %zu steps "
              "(first %.0f ms), loss %.4f\n",
              preset.c_str(), cfg.height, cfg.width, cfg.batch, ba.c_str(), replay.c_str(), timed[timed.size() / 2],
              timed.front(), timed.size(), ms.front(), loss);
  std::printf("peak device memory %.1f MiB\n", dev.peak_bytes_allocated() / 1048576.0);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_step: %s\n", e.what());
    return 1;
  }
}
