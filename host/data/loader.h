#pragma once
// The training loader: snippets of consecutive frames from KITTI raw (or Cityscapes) videos,
// resized to the network input with intrinsics scaled, augmented, decoded on a pool of threads
// that prepares batches ahead. The order and the augmentation of an epoch depend only on
// (seed, epoch), never on thread timing.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace vkdba::data {

struct FrameIndex;

struct LoaderConfig {
  std::string root;            // dataset root (KITTI raw layout)
  std::string split_file;      // list of "date/drive frame side" lines; frames are snippet centres
  int height = 64, width = 192;  // network input size
  int batch = 4;
  int snippet = 3;             // frames per snippet (target is the middle one)
  // Neighbours are this many kept frames apart: at a small input size a wider baseline gives the
  // photometric loss the parallax (in pixels) that consecutive frames give at full size.
  int frame_stride = 1;
  bool augment = true;
  bool filter_static = true;
  double static_flow_px = 1.0;  // mean flow (pixels of the source images) below which a frame is static
  uint64_t seed = 0;
  int threads = 2;             // decoding/augmentation pool
  int prefetch = 2;            // batches prepared ahead
  // "kitti_raw" (default) or "cityscapes": then root holds leftImg8bit_sequence/ and camera/,
  // split_file may be empty (every frame of cityscapes_split with neighbours is a centre) and
  // the bottom quarter (the hood) is cropped before resizing.
  std::string format = "kitti_raw";
  std::string cityscapes_split = "train";
  // Data parallel: the global batch is shards * batch snippets of the epoch's order, and this
  // loader gives items shard * batch .. (shard + 1) * batch - 1 of each (host/train/distributed.h).
  int shards = 1, shard = 0;
  // Optional folder for the static-filter results (one small file per video, keyed by the
  // settings and the frames' names, sizes and times), so later runs skip the optical flow.
  std::string cache_dir;
  // The split's files found beforehand (build_frame_index): the loader then lists no folder and
  // reads neither split_file nor root; the static filter needs whole videos and is refused.
  std::shared_ptr<const FrameIndex> index;
};

struct Batch {
  int B = 0, S = 0, H = 0, W = 0;   // S = frames per snippet
  std::vector<float> images;        // [B, S, 3, H, W] in [0,1], unaugmented (for the loss); flipped with the snippet
  std::vector<float> images_aug;    // [B, S, 3, H, W] augmented (for the networks)
  std::vector<float> K;             // [B, 3, 3] row-major intrinsics at H x W (after flip)
  std::vector<std::string> ids;     // "date/drive frame side" of each target
};

class Loader {
 public:
  explicit Loader(const LoaderConfig&);
  ~Loader();
  Loader(const Loader&) = delete;
  Loader& operator=(const Loader&) = delete;

  size_t size() const;                 // snippets in the split after filtering
  size_t batches_per_epoch() const;    // size()/(batch*shards), last partial batch dropped
  // Shuffled pass, deterministic for (seed, epoch); skip: snippets of its order already consumed
  // (a resumed run, whatever its number of shards was), the batches start after them.
  void start_epoch(int epoch, size_t skip = 0);
  bool next(Batch& out);               // false at the end of the epoch (starts epoch 0 if none)

  // Target ids of the snippets in dataset order, and how many split entries were dropped as
  // static or for lack of neighbours.
  const std::vector<std::string>& sample_ids() const;
  size_t dropped_static() const;
  size_t dropped_edge() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace vkdba::data
