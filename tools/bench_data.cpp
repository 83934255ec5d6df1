// Data-layer benchmark: how fast the generator renders frames and how fast the loader delivers
// training batches, at the paper's input size by default (192 x 640, batch 4, 3-frame snippets).
//
//   bench_data [--height 192] [--width 640] [--frames 40] [--threads N] [--loader-threads 2]
//              [--epochs 2] [--keep DIR] [--full-size]
// --full-size adds the loader's snippets/s at the input size from KITTI-size (375 x 1242) files,
// PNG and the same frames as JPEG, with the static filter off as for the shipped splits.
#include <CLI/CLI.hpp>
#include <chrono>
#include <ctime>
#include <cstdio>
#include <filesystem>
#include <unistd.h>

#include "host/common/error.h"
#include "host/data/gen/dataset.h"
#include "host/data/gen/render.h"
#include "host/data/kitti_calib.h"
#include "host/data/loader.h"
#include "host/data/parallel.h"

#include <opencv2/imgcodecs.hpp>

using namespace vkdba::data;
namespace fs = std::filesystem;

static double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Process CPU time (all threads): on a shared machine, rate = work / (CPU time / threads) is
// the better estimate of what the threads would do alone.
static double cpu_seconds() {
  timespec t;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

// Snippets per second of the loader over `epochs` epochs (batch 4, 3 frames, augmentation on).
// The training loader's settings for the benchmark: batches of 4 three-frame snippets.
static LoaderConfig bench_loader(const std::string& root, const std::string& split, int height, int width, int threads) {
  LoaderConfig lc;
  lc.root = root;
  lc.split_file = split;
  lc.height = height;
  lc.width = width;
  lc.batch = 4;
  lc.snippet = 3;
  lc.threads = threads;
  lc.prefetch = 2;
  return lc;
}

static void time_loader(const LoaderConfig& lc, int epochs, const char* what) {
  Loader loader(lc);
  size_t batches = 0;
  const auto t0 = std::chrono::steady_clock::now();
  const double c0 = cpu_seconds();
  for (int e = 0; e < epochs; ++e) {
    loader.start_epoch(e);
    Batch b;
    while (loader.next(b)) ++batches;
  }
  const double wall = seconds_since(t0), cpu = cpu_seconds() - c0;
  const double snippets = 4.0 * static_cast<double>(batches), per_core = snippets / cpu;
  // A step of 100 ms at batch 4 takes 40 snippets/s.
  std::printf("loader from %s: %.1f snippets/s wall, %.1f per CPU-second (%zu batches at %dx%d); a 100 ms step of "
              "batch 4 needs %.1f cores\n",
              what, snippets / wall, per_core, batches, lc.height, lc.width, 40.0 / per_core);
}

// A KITTI-size drive (no lidar), then the loader from its PNGs and from a JPEG copy.
static void full_size(int height, int width, int frames, int threads, int loader_threads, int epochs) {
  const fs::path root = fs::temp_directory_path() / ("vkdba_bench_full_" + std::to_string(getpid()));
  GenerateConfig cfg;
  cfg.out = (root / "png").string();
  cfg.seed = 2;
  cfg.height = 375;
  cfg.width = 1242;
  cfg.drives = 1;
  cfg.frames = frames;
  cfg.test_drives = 0;
  cfg.odometry_sequences = {};
  cfg.write_lidar = false;
  cfg.threads = threads;
  cfg.progress = false;
  const GeneratedDataset ds = generate_dataset(cfg);
  fs::copy(root / "png", root / "jpg", fs::copy_options::recursive);
  for (const auto& e : fs::recursive_directory_iterator(root / "jpg"))
    if (e.path().extension() == ".png" && e.path().parent_path().filename() == "data") {
      const cv::Mat img = cv::imread(e.path().string(), cv::IMREAD_COLOR);
      cv::imwrite(fs::path(e.path()).replace_extension(".jpg").string(), img, {cv::IMWRITE_JPEG_QUALITY, 95});
      fs::remove(e.path());
    }
  LoaderConfig lc = bench_loader((root / "png").string(), ds.train_split, height, width, loader_threads);
  lc.filter_static = false;
  time_loader(lc, epochs, "375x1242 png");
  lc.root = (root / "jpg").string();
  time_loader(lc, epochs, "375x1242 jpg");
  fs::remove_all(root);
}

int main(int argc, char** argv) {
  int height = 192, width = 640, frames = 40, threads = hardware_threads(), loader_threads = 2, epochs = 2;
  std::string keep;
  bool full = false;
  CLI::App app{"bench_data: generator render rate and loader batch rate"};
  app.add_option("--height", height, "image and network input height")->capture_default_str();
  app.add_option("--width", width, "image and network input width")->capture_default_str();
  app.add_option("--frames", frames, "frames per drive (two drives)")->capture_default_str();
  app.add_option("--threads", threads, "render threads")->capture_default_str();
  app.add_option("--loader-threads", loader_threads, "loader decode/augment threads")->capture_default_str();
  app.add_option("--epochs", epochs, "loader epochs timed")->capture_default_str();
  app.add_option("--keep", keep, "write the dataset here and keep it (default: a temporary folder)");
  app.add_flag("--full-size", full, "also time the loader from 375x1242 png and jpg files (one drive of --frames)");
  CLI11_PARSE(app, argc, argv);
  try {
    std::printf("data benchmark at %dx%d, %d render threads, %d hardware threads\n", height, width, threads,
                hardware_threads());
    // 1. The renderer alone: one camera image per frame, frames in parallel.
    GenerateConfig cfg;
    cfg.seed = 1;
    cfg.height = height;
    cfg.width = width;
    const gen::Scene scene = raw_drive_scene(cfg, 1, frames);
    const KittiCalib calib = make_kitti_calib(height, width);
    gen::render_view(scene, 0, gen::kitti_camera(calib, scene.frames[0].T_world_imu, 2), 0);  // warm-up
    auto t0 = std::chrono::steady_clock::now();
    double c0 = cpu_seconds();
    parallel_for(frames, threads, [&](int64_t f) {
      gen::render_view(scene, static_cast<int>(f), gen::kitti_camera(calib, scene.frames[static_cast<size_t>(f)].T_world_imu, 2), 1);
    });
    const double render_s = seconds_since(t0), render_cpu = cpu_seconds() - c0;
    std::printf("render: %.2f images/s wall, %.2f per CPU-second x %d threads = %.2f (one camera image of %dx%d)\n",
                frames / render_s, frames / render_cpu, threads, threads * frames / render_cpu, height, width);

    // 2. Whole KITTI raw frames written to disk: two cameras, exact depth, lidar, OXTS.
    const fs::path root = keep.empty() ? fs::temp_directory_path() / ("vkdba_bench_data_" + std::to_string(getpid())) : fs::path(keep);
    cfg.out = root.string();
    cfg.drives = 2;
    cfg.frames = frames;
    cfg.test_drives = 0;
    cfg.odometry_sequences = {};
    cfg.threads = threads;
    cfg.progress = false;
    cfg.force = !keep.empty();
    cfg.scene.min_stop_frames = frames;  // each drive stops once, as real drives do
    t0 = std::chrono::steady_clock::now();
    c0 = cpu_seconds();
    const GeneratedDataset ds = generate_dataset(cfg);
    const double gen_s = seconds_since(t0), gen_cpu = cpu_seconds() - c0;
    std::printf("generate: %.2f KITTI raw frames/s wall, CPU-time rate %.2f with %d threads (2 images + exact depth + "
                "360-degree lidar + OXTS written)\n",
                2 * frames / gen_s, threads * 2 * frames / gen_cpu, threads);

    // 3. The loader: construction (listing and static-frame filtering), then batches.
    const LoaderConfig lc = bench_loader(ds.root, ds.train_split, height, width, loader_threads);
    t0 = std::chrono::steady_clock::now();
    c0 = cpu_seconds();
    Loader loader(lc);
    const double build_s = seconds_since(t0), build_cpu = cpu_seconds() - c0;
    std::printf("loader setup: %.2f s wall, %.2f s CPU for %zu snippets of %d frames (static filter dropped %zu; flow "
                "at %dx%d)\n",
                build_s, build_cpu, loader.size(), 2 * frames, loader.dropped_static(), height, width);
    size_t batches = 0;
    t0 = std::chrono::steady_clock::now();
    c0 = cpu_seconds();
    for (int e = 0; e < epochs; ++e) {
      loader.start_epoch(e);
      Batch b;
      while (loader.next(b)) ++batches;
    }
    const double load_s = seconds_since(t0), load_cpu = cpu_seconds() - c0;
    std::printf("loader: %.2f batches/s wall, CPU-time rate %.2f with %d threads (batch 4, 3-frame snippets, %dx%d, "
                "augmentation on, prefetch 2; %zu batches)\n",
                batches / load_s, loader_threads * batches / load_cpu, loader_threads, height, width, batches);
    if (keep.empty()) fs::remove_all(root);
    if (full) full_size(height, width, frames, threads, loader_threads, epochs);
  } catch (const vkdba::Error& e) {
    std::fprintf(stderr, "bench_data: %s\n", e.what());
    return 1;
  }
  return 0;
}
