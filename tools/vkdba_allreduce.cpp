// What data-parallel training exchanges each step, per preset: the trainable parameters, the
// bytes of the flat gradient every rank allreduces (trainable_elems() * 4, views 256-byte
// aligned), and the link bandwidth a ring allreduce needs to stay under a share of a step
// (each rank sends and receives 2 (N-1) / N of the bytes). Paper figures: nothing is run.
//
//   vkdba_allreduce [--step-ms 72] [--share 0.1] [--ranks 8,64]
#include <CLI/CLI.hpp>

#include <cstdio>
#include <string>
#include <vector>

#include "host/graph/params.h"
#include "host/model/model.h"

using namespace vkdba;

int main(int argc, char** argv) {
  CLI::App app{"vkdba_allreduce: bytes each data-parallel step exchanges, and the bandwidth a ring allreduce needs"};
  double step_ms = 72, share = 0.1;
  std::vector<int> ranks = {8, 64};
  app.add_option("--step-ms", step_ms, "the step's time on one device (ms)")->check(CLI::PositiveNumber);
  app.add_option("--share", share, "the part of the step the allreduce may take")->check(CLI::Range(1e-6, 1.0));
  app.add_option("--ranks", ranks, "world sizes")->delimiter(',')->check(CLI::Range(2, 1 << 20));
  CLI11_PARSE(app, argc, argv);
  std::printf("| preset | parameters | gradient bytes per step |");
  for (int n : ranks) std::printf(" %d ranks: bytes sent per rank | link for %.0f%% of %.0f ms |", n, 100 * share, step_ms);
  std::printf("\n|---|---|---|");
  for (size_t i = 0; i < ranks.size(); ++i) std::printf("---|---|");
  std::printf("\n");
  for (const char* preset : {"tiny", "cpu", "paper"}) {
    graph::ParamStore ps;
    model::register_parameters(ps, model::preset_config(preset));
    int64_t count = 0, elems = 0;  // elems: the flat tensor's trainable prefix, padding included
    for (const auto& e : ps.entries())
      if (e.trainable) {
        const int64_t n = shape_numel(e.shape);
        count += n;
        elems += (n + 63) / 64 * 64;
      }
    const double bytes = 4.0 * static_cast<double>(elems);
    std::printf("| %s | %lld | %.1f MB |", preset, static_cast<long long>(count), bytes / 1e6);
    for (int n : ranks) {
      const double sent = 2.0 * (n - 1) / n * bytes;
      const double gbit_s = sent * 8 / (share * step_ms * 1e-3) / 1e9;
      std::printf(" %.1f MB | %.1f Gbit/s (%.2f GB/s) |", sent / 1e6, gbit_s, gbit_s / 8);
    }
    std::printf("\n");
  }
  return 0;
}
