#include "host/data/loader.h"

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "host/common/error.h"
#include "host/data/augment.h"
#include "host/data/cityscapes.h"
#include "host/data/frame_index.h"
#include "host/data/image_io.h"
#include "host/data/intrinsics.h"
#include "host/data/kitti_calib.h"
#include "host/data/kitti_raw.h"
#include "host/data/parallel.h"
#include "host/data/rng.h"
#include "host/data/split.h"
#include "host/data/static_filter.h"
#include "host/data/text.h"

namespace vkdba::data {

namespace fs = std::filesystem;

namespace {

// One monocular video: its frames (after static filtering) and intrinsics at its native size.
struct Clip {
  std::string name;                // "date/drive" or "city_seq"
  char side = 'l';
  std::vector<std::string> paths;  // in time order
  std::vector<int64_t> frames;     // frame number of each path
  Eigen::Matrix3d K;               // at the native (after-crop) size
  bool crop_hood = false;
};

struct Sample {
  int clip;
  int centre;  // index into the clip's paths
  std::string id;
};

struct Slot {
  Batch batch;
  std::atomic<int> remaining{0};
  std::exception_ptr error;
  bool ready = false;
};

struct Epoch {
  int number = 0;
  size_t first = 0, batches = 0;  // order's items skipped; batches of this loader's shard
  std::vector<size_t> order;
  std::vector<std::unique_ptr<Slot>> slots;
  std::atomic<bool> cancelled{false};
  std::mutex mu;
  std::condition_variable cv;
};

}  // namespace

struct Loader::Impl {
  LoaderConfig cfg;
  std::vector<Clip> clips;
  std::vector<Sample> samples;
  std::vector<std::string> ids;
  size_t dropped_static = 0, dropped_edge = 0;
  std::unique_ptr<ThreadPool> pool;
  std::shared_ptr<Epoch> epoch;
  size_t consumed = 0, scheduled = 0;
  std::vector<Batch> spare;  // buffers handed back by next(), reused without clearing

  cv::Mat load_native(const Clip& c, size_t i) const {
    cv::Mat img = load_image(c.paths[i]);
    return c.crop_hood ? crop_hood(img) : img;
  }

  // The cache file of a clip's static-filter result: FNV-1a of the settings and of every
  // frame's name, size and modification time.
  std::string cache_path(const Clip& clip) const {
    if (cfg.cache_dir.empty()) return "";
    uint64_t h = 1469598103934665603ull;
    auto mix = [&](const std::string& s) {
      for (unsigned char ch : s) h = (h ^ ch) * 1099511628211ull;
      h = (h ^ 0xff) * 1099511628211ull;
    };
    mix("static-v1 " + std::to_string(cfg.height) + "x" + std::to_string(cfg.width) + " " +
        fmt_exact(cfg.static_flow_px) + " " + clip.name + " " + clip.side + (clip.crop_hood ? " hood" : ""));
    for (const std::string& p : clip.paths) {
      std::error_code ec;
      const auto size = fs::file_size(p, ec);
      const auto time = fs::last_write_time(p, ec).time_since_epoch().count();
      mix(fs::path(p).filename().string() + " " + std::to_string(size) + " " + std::to_string(time));
    }
    char name[40];
    std::snprintf(name, sizeof name, "static_%016llx.txt", static_cast<unsigned long long>(h));
    return (fs::path(cfg.cache_dir) / name).string();
  }

  // Filters the clip's frames, then turns the wanted centres into samples.
  void add_clip(Clip clip, const std::vector<std::pair<int64_t, std::string>>& centres, int threads) {
    const int n = static_cast<int>(clip.paths.size());
    std::vector<int> keep;
    const std::string cache = cfg.filter_static && n > 1 ? cache_path(clip) : "";
    if (!cache.empty() && fs::exists(cache)) {
      try {
        for (const Line& l : split_lines(read_text_file(cache))) {
          int64_t i;
          if (!parse_int64(trim(l.text), i) || i < 0 || i >= n) fail("bad entry");
          keep.push_back(static_cast<int>(i));
        }
      } catch (const Error&) {
        keep.clear();  // unreadable: compute again
      }
    }
    if (!keep.empty()) {
      // From the cache.
    } else if (cfg.filter_static && n > 1) {
      // Flow is computed at the input size; the threshold is in pixels of the source images.
      const double source_px = image_size(clip.paths.front()).width / static_cast<double>(cfg.width);
      keep = filter_static_frames(
          n,
          [&](int i) {
            cv::Mat g = load_image_gray(clip.paths[static_cast<size_t>(i)]);
            if (clip.crop_hood) g = g.rowRange(0, cityscapes_kept_rows(g.rows));
            return resize_image(g, cfg.height, cfg.width);
          },
          cfg.static_flow_px / source_px, threads);
      if (!cache.empty()) {
        std::string text;
        for (int i : keep) text += std::to_string(i) + "\n";
        write_text_file(cache, text);
      }
    } else {
      for (int i = 0; i < n; ++i) keep.push_back(i);
    }
    Clip kept = clip;
    kept.paths.clear();
    kept.frames.clear();
    for (int i : keep) {
      kept.paths.push_back(clip.paths[static_cast<size_t>(i)]);
      kept.frames.push_back(clip.frames[static_cast<size_t>(i)]);
    }
    std::map<int64_t, int> pos;
    for (size_t i = 0; i < kept.frames.size(); ++i) pos[kept.frames[i]] = static_cast<int>(i);
    const int half = cfg.snippet / 2 * cfg.frame_stride, m = static_cast<int>(kept.paths.size());
    const int ci = static_cast<int>(clips.size());
    for (const auto& [frame, id] : centres) {
      auto it = pos.find(frame);
      if (it == pos.end()) { ++dropped_static; continue; }
      if (it->second - half < 0 || it->second + half >= m) { ++dropped_edge; continue; }
      samples.push_back({ci, it->second, id});
    }
    clips.push_back(std::move(kept));
  }

  void build_kitti(int threads) {
    const auto entries = read_split(cfg.split_file);
    // Group the centres by (folder, side), keeping the split's order of first appearance.
    std::vector<std::pair<std::string, char>> groups;
    std::map<std::pair<std::string, char>, std::vector<std::pair<int64_t, std::string>>> centres;
    for (const SplitEntry& e : entries) {
      auto key = std::make_pair(e.folder, e.side);
      if (!centres.count(key)) groups.push_back(key);
      centres[key].push_back({e.frame, e.id()});
    }
    std::map<std::string, KittiCalib> calibs;
    for (const auto& key : groups) {
      const auto& [folder, side] = key;
      const fs::path drive = fs::path(cfg.root) / folder;
      const int cam = side == 'r' ? 3 : 2;
      const std::string dir = (drive / ("image_0" + std::to_string(cam)) / "data").string();
      Clip c;
      c.name = folder;
      c.side = side;
      for (const FrameFile& f : list_frame_files(dir)) {
        c.paths.push_back(f.path);
        c.frames.push_back(f.index);
      }
      if (c.paths.empty()) fail("split ", cfg.split_file, ": folder ", dir, " has no images");
      for (const auto& [frame, id] : centres[key])
        if (!std::binary_search(c.frames.begin(), c.frames.end(), frame))
          fail("split ", cfg.split_file, ": entry '", id, "': no image ", frame_name(frame), ".png or .jpg in ", dir);
      // The date folder is the drive folder's parent.
      const std::string date_dir = drive.parent_path().string();
      if (!calibs.count(date_dir)) calibs.emplace(date_dir, read_kitti_calib(date_dir));
      const KittiCalib& k = calibs.at(date_dir);
      // Images may have been converted to another size: scale K from S_rect to the file's size.
      const cv::Size sz = image_size(c.paths.front());
      c.K = scale_intrinsics(k.K_rect(cam), sz.width / static_cast<double>(k.width(cam)),
                             sz.height / static_cast<double>(k.height(cam)));
      add_clip(std::move(c), centres[key], threads);
    }
  }

  void build_cityscapes(int threads) {
    const auto seqs = list_cityscapes_sequences(cfg.root, cfg.cityscapes_split);
    std::map<std::string, std::vector<SplitEntry>> wanted;
    const bool all = cfg.split_file.empty();
    if (!all)
      for (const SplitEntry& e : read_split(cfg.split_file)) wanted[e.folder].push_back(e);
    for (const auto& q : seqs) {
      Clip c;
      char buf[32];
      std::snprintf(buf, sizeof buf, "_%06lld", static_cast<long long>(q.seq));
      c.name = q.city + "/" + q.city + buf;
      c.paths = q.images;
      c.frames = q.frames;
      c.crop_hood = true;
      const CityscapesCamera cam = read_cityscapes_camera(q.camera);
      c.K = cam.K();  // cropping the bottom keeps K
      std::vector<std::pair<int64_t, std::string>> centres;
      if (all) {
        for (int64_t f : q.frames) centres.push_back({f, SplitEntry{c.name, f, 'l'}.id()});
      } else if (wanted.count(c.name)) {
        for (const SplitEntry& e : wanted[c.name]) centres.push_back({e.frame, e.id()});
      } else {
        continue;
      }
      add_clip(std::move(c), centres, threads);
    }
  }

  void build_from_index(int threads) {
    for (const IndexClip& ic : cfg.index->clips) {
      Clip c;
      c.name = ic.name;
      c.side = ic.side;
      c.paths = ic.paths;
      for (size_t i = 0; i < ic.paths.size(); ++i) c.frames.push_back(ic.first_frame + static_cast<int64_t>(i));
      c.K = ic.K;
      add_clip(std::move(c), ic.centres, threads);
    }
  }

  void process(const std::shared_ptr<Epoch>& ep, size_t b, int slot_index) {
    Slot& slot = *ep->slots[b];
    if (ep->cancelled) return;
    const size_t B = static_cast<size_t>(cfg.batch);
    const size_t si = ep->order[ep->first + (b * static_cast<size_t>(cfg.shards) + static_cast<size_t>(cfg.shard)) * B +
                                static_cast<size_t>(slot_index)];
    const Sample& s = samples[si];
    const Clip& c = clips[static_cast<size_t>(s.clip)];
    const int S = cfg.snippet, H = cfg.height, W = cfg.width, half = S / 2;
    const size_t plane = static_cast<size_t>(H) * W, frame_floats = 3 * plane;
    AugmentParams aug;
    if (cfg.augment) aug = draw_augmentation(hash_key(cfg.seed, static_cast<uint64_t>(ep->number), si));
    Eigen::Matrix3d K;
    for (int f = 0; f < S; ++f) {
      cv::Mat img = load_native(c, static_cast<size_t>(s.centre + (f - half) * cfg.frame_stride));
      ResizedImage r = resize_with_intrinsics(img, c.K, H, W);
      if (aug.flip) {
        cv::flip(r.image, r.image, 1);
        r.K = flip_intrinsics(r.K, W);
      }
      if (f == half) K = r.K;
      float* dst = slot.batch.images.data() + (static_cast<size_t>(slot_index) * S + f) * frame_floats;
      for (int y = 0; y < H; ++y) {
        const float* p = r.image.ptr<float>(y);
        for (int x = 0; x < W; ++x)
          for (int ch = 0; ch < 3; ++ch) dst[ch * plane + static_cast<size_t>(y) * W + x] = p[3 * x + ch];
      }
      float* adst = slot.batch.images_aug.data() + (dst - slot.batch.images.data());
      if (cfg.augment) apply_photometric(dst, adst, plane, aug);
      else std::memcpy(adst, dst, frame_floats * sizeof(float));
    }
    float* k = slot.batch.K.data() + static_cast<size_t>(slot_index) * 9;
    for (int i = 0; i < 9; ++i) k[i] = static_cast<float>(K(i / 3, i % 3));
    slot.batch.ids[static_cast<size_t>(slot_index)] = s.id;
  }

  void schedule() {
    const size_t nb = epoch->batches;
    const size_t limit = std::min(nb, consumed + static_cast<size_t>(std::max(cfg.prefetch, 0)) + 1);
    for (; scheduled < limit; ++scheduled) {
      auto ep = epoch;
      Slot& slot = *ep->slots[scheduled];
      if (!spare.empty()) {
        slot.batch = std::move(spare.back());
        spare.pop_back();
      }
      Batch& bt = slot.batch;
      bt.B = cfg.batch;
      bt.S = cfg.snippet;
      bt.H = cfg.height;
      bt.W = cfg.width;
      // Every value is written by the tasks, so recycled buffers need no clearing.
      const size_t n = static_cast<size_t>(bt.B) * bt.S * 3 * bt.H * bt.W;
      bt.images.resize(n);
      bt.images_aug.resize(n);
      bt.K.resize(static_cast<size_t>(bt.B) * 9);
      bt.ids.resize(static_cast<size_t>(bt.B));
      slot.remaining = cfg.batch;
      const size_t b = scheduled;
      for (int i = 0; i < cfg.batch; ++i) {
        pool->submit([this, ep, b, i] {
          Slot& sl = *ep->slots[b];
          try {
            process(ep, b, i);
          } catch (...) {
            std::lock_guard<std::mutex> lk(ep->mu);
            if (!sl.error) sl.error = std::current_exception();
          }
          if (--sl.remaining == 0) {
            std::lock_guard<std::mutex> lk(ep->mu);
            sl.ready = true;
            ep->cv.notify_all();
          }
        });
      }
    }
  }

  void cancel() {
    if (epoch) epoch->cancelled = true;
    if (pool) pool->wait_idle();
  }
};

Loader::Loader(const LoaderConfig& cfg) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.cfg = cfg;
  VKDBA_CHECK(cfg.height > 0 && cfg.width > 0, "loader: input size ", cfg.width, "x", cfg.height, " must be positive");
  VKDBA_CHECK(cfg.batch > 0, "loader: batch ", cfg.batch, " must be positive");
  VKDBA_CHECK(cfg.snippet >= 1 && cfg.snippet % 2 == 1, "loader: snippet ", cfg.snippet,
              " must be odd (the target is the middle frame)");
  VKDBA_CHECK(cfg.shards >= 1 && cfg.shard >= 0 && cfg.shard < cfg.shards, "loader: shard ", cfg.shard, " of ",
              cfg.shards, " does not exist");
  VKDBA_CHECK(cfg.frame_stride >= 1, "loader: frame_stride ", cfg.frame_stride, " must be at least 1");
  const int threads = std::max(1, cfg.threads);
  if (cfg.index) {
    VKDBA_CHECK(!cfg.filter_static, "loader: the static filter needs whole videos, not a split's frame index");
    m.build_from_index(threads);
  } else if (cfg.format == "kitti_raw") {
    VKDBA_CHECK(!cfg.split_file.empty(), "loader: split_file is empty");
    m.build_kitti(threads);
  } else if (cfg.format == "cityscapes") {
    m.build_cityscapes(threads);
  } else {
    fail("loader: unknown format '", cfg.format, "' (kitti_raw or cityscapes)");
  }
  for (const Sample& s : m.samples) m.ids.push_back(s.id);
  m.pool = std::make_unique<ThreadPool>(threads);
}

Loader::~Loader() { impl_->cancel(); }

size_t Loader::size() const { return impl_->samples.size(); }
size_t Loader::batches_per_epoch() const {
  return impl_->samples.size() / (static_cast<size_t>(impl_->cfg.batch) * static_cast<size_t>(impl_->cfg.shards));
}
const std::vector<std::string>& Loader::sample_ids() const { return impl_->ids; }
size_t Loader::dropped_static() const { return impl_->dropped_static; }
size_t Loader::dropped_edge() const { return impl_->dropped_edge; }

void Loader::start_epoch(int epoch, size_t skip) {
  Impl& m = *impl_;
  m.cancel();
  auto ep = std::make_shared<Epoch>();
  ep->number = epoch;
  ep->order.resize(m.samples.size());
  for (size_t i = 0; i < ep->order.size(); ++i) ep->order[i] = i;
  Rng rng(hash_key(m.cfg.seed, static_cast<uint64_t>(epoch), 0x5eedull));
  for (size_t i = ep->order.size(); i > 1; --i)
    std::swap(ep->order[i - 1], ep->order[static_cast<size_t>(rng.uniform_int(0, static_cast<int64_t>(i) - 1))]);
  ep->first = std::min(skip, ep->order.size());
  ep->batches = (ep->order.size() - ep->first) / (static_cast<size_t>(m.cfg.batch) * static_cast<size_t>(m.cfg.shards));
  for (size_t b = 0; b < ep->batches; ++b) ep->slots.push_back(std::make_unique<Slot>());
  m.epoch = ep;
  m.consumed = m.scheduled = 0;
  m.schedule();
}

bool Loader::next(Batch& out) {
  Impl& m = *impl_;
  if (!m.epoch) start_epoch(0);
  const size_t nb = m.epoch->batches;
  if (m.consumed >= nb) return false;
  m.schedule();
  auto ep = m.epoch;
  Slot& slot = *ep->slots[m.consumed];
  {
    std::unique_lock<std::mutex> lk(ep->mu);
    ep->cv.wait(lk, [&] { return slot.ready; });
  }
  if (slot.error) {
    auto e = slot.error;
    m.consumed = nb;  // the epoch ends here
    std::rethrow_exception(e);
  }
  std::swap(out, slot.batch);  // the caller's previous buffers come back for reuse
  if (slot.batch.images.capacity() == out.images.size()) m.spare.push_back(std::move(slot.batch));
  slot.batch = Batch();
  ++m.consumed;
  m.schedule();
  return true;
}

}  // namespace vkdba::data
