// vkdba-test: cpu-only
// The training loader on generated data: batch shapes, determinism for a seed whatever the
// threads, flips with their intrinsics, static frames filtered, resizing with intrinsics,
// other image sizes and .jpg, Cityscapes sequences, and clear errors.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include "host/common/error.h"
#include "host/data/augment.h"
#include "host/data/cityscapes.h"
#include "host/data/gen/dataset.h"
#include "host/data/image_io.h"
#include "host/data/intrinsics.h"
#include "host/data/kitti_calib.h"
#include "host/data/kitti_raw.h"
#include "host/data/loader.h"
#include "host/data/split.h"
#include "host/data/text.h"

using namespace vkdba;
using namespace vkdba::data;
namespace fs = std::filesystem;

namespace {

class DataLoader : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new fs::path(fs::temp_directory_path() / ("vkdba_test_loader_" + std::to_string(getpid())));
    fs::remove_all(*root_);
    GenerateConfig c;
    c.out = root_->string();
    c.seed = 11;
    c.drives = 2;
    c.frames = 80;
    c.test_drives = 1;
    c.test_frames = 8;
    c.test_list_per_drive = 3;
    c.odometry_sequences = {};
    c.cityscapes_sequences = 1;
    c.lidar_fov_deg = 90;
    c.scene.min_stop_frames = 40;  // each short drive stops once, briefly, between brisk runs
    c.scene.stop_min_s = 0.6;
    c.scene.stop_max_s = 1.0;
    c.scene.speed_min = 8;
    c.scene.accel = 2.5;
    c.progress = false;
    ds_ = new GeneratedDataset(generate_dataset(c));
  }
  static void TearDownTestSuite() {
    fs::remove_all(*root_);
    delete root_;
    delete ds_;
  }
  static LoaderConfig config() {
    LoaderConfig c;
    c.root = root_->string();
    c.split_file = ds_->train_split;
    c.height = 64;
    c.width = 192;
    c.batch = 4;
    c.snippet = 3;
    c.seed = 5;
    c.cache_dir = (*root_ / "cache").string();  // the static filter runs once for all tests
    return c;
  }
  // Frames during which the car stood (moved == 0), or (fast) drove at >= 4 m/s, per drive folder.
  static std::set<std::pair<std::string, int64_t>> static_frames(bool fast = false) {
    std::set<std::pair<std::string, int64_t>> out;
    for (const auto& d : ds_->train_drives) {
      std::istringstream in(read_text_file((*root_ / d / "exact" / "frames.txt").string()));
      std::string line;
      std::getline(in, line);  // header
      int64_t f;
      double t, v, s;
      int moved;
      while (in >> f >> t >> v >> moved >> s)
        if (fast ? v >= 4.0 : !moved) out.insert({d, f});
    }
    return out;
  }
  // The first n batches of epoch e (all when n < 0).
  static std::vector<Batch> epoch(Loader& l, int e, int n = -1) {
    std::vector<Batch> out;
    l.start_epoch(e);
    Batch b;
    while ((n < 0 || static_cast<int>(out.size()) < n) && l.next(b)) out.push_back(b);
    return out;
  }
  static fs::path* root_;
  static GeneratedDataset* ds_;
};
fs::path* DataLoader::root_ = nullptr;
GeneratedDataset* DataLoader::ds_ = nullptr;

SplitEntry parse_id(const std::string& id) { return parse_split(id, "id").front(); }

}  // namespace

TEST_F(DataLoader, BatchShapes) {
  Loader l(config());
  ASSERT_GT(l.size(), 20u);
  EXPECT_EQ(l.batches_per_epoch(), l.size() / 4);
  auto batches = epoch(l, 0);
  ASSERT_EQ(batches.size(), l.batches_per_epoch());
  const Batch& b = batches[0];
  EXPECT_EQ(b.B, 4);
  EXPECT_EQ(b.S, 3);
  EXPECT_EQ(b.H, 64);
  EXPECT_EQ(b.W, 192);
  EXPECT_EQ(b.images.size(), 4u * 3 * 3 * 64 * 192);
  EXPECT_EQ(b.images_aug.size(), b.images.size());
  EXPECT_EQ(b.K.size(), 4u * 9);
  EXPECT_EQ(b.ids.size(), 4u);
  for (float v : b.images) ASSERT_TRUE(v >= 0 && v <= 1);
  for (float v : b.images_aug) ASSERT_TRUE(v >= 0 && v <= 1);
  EXPECT_NE(b.images, b.images_aug);
  // Every sample once per epoch (the partial last batch dropped).
  std::multiset<std::string> seen;
  for (const auto& x : batches)
    for (const auto& id : x.ids) seen.insert(id);
  EXPECT_EQ(seen.size(), batches.size() * 4);
  EXPECT_EQ(std::set<std::string>(seen.begin(), seen.end()).size(), seen.size());
  for (const auto& id : seen) EXPECT_EQ(parse_id(id).id(), id);
  Batch extra;
  EXPECT_FALSE(l.next(extra));
  // Snippets of 5.
  LoaderConfig c5 = config();
  c5.snippet = 5;
  Loader l5(c5);
  Batch b5;
  ASSERT_TRUE(l5.next(b5));
  EXPECT_EQ(b5.S, 5);
  EXPECT_EQ(b5.images.size(), 4u * 5 * 3 * 64 * 192);
  EXPECT_LT(l5.size(), l.size());
}

// frame_stride 2 with 3 frames takes the same neighbours as frames 0, 2 and 4 of a 5-frame
// snippet: the same centres survive (both need two kept frames each side), in the same order.
TEST_F(DataLoader, FrameStrideTakesFartherNeighbours) {
  LoaderConfig c5 = config(), s2 = config();
  c5.snippet = 5;
  c5.augment = false;
  s2.frame_stride = 2;
  s2.augment = false;
  Loader l5(c5), l2(s2);
  ASSERT_EQ(l5.size(), l2.size());
  const auto b5 = epoch(l5, 0, 2), b2 = epoch(l2, 0, 2);
  ASSERT_EQ(b5.size(), 2u);
  ASSERT_EQ(b2.size(), 2u);
  const size_t fr = 3 * 64 * 192;
  for (size_t k = 0; k < 2; ++k) {
    EXPECT_EQ(b5[k].ids, b2[k].ids);
    EXPECT_EQ(b5[k].K, b2[k].K);
    for (size_t i = 0; i < 4; ++i)
      for (size_t f = 0; f < 3; ++f)
        EXPECT_TRUE(std::equal(b2[k].images.begin() + (i * 3 + f) * fr, b2[k].images.begin() + (i * 3 + f + 1) * fr,
                               b5[k].images.begin() + (i * 5 + 2 * f) * fr))
            << "batch " << k << " snippet " << i << " frame " << f;
  }
  s2.frame_stride = 0;
  EXPECT_THROW(Loader{s2}, vkdba::Error);
}

TEST_F(DataLoader, DeterministicForASeed) {
  LoaderConfig a = config(), b = config(), c = config();
  a.threads = 1;
  a.prefetch = 0;
  b.threads = 3;
  b.prefetch = 4;
  c.seed = 6;
  Loader la(a), lb(b), lc(c);
  for (int e : {0, 1}) {
    auto ba = epoch(la, e, e == 0 ? -1 : 3), bb = epoch(lb, e, e == 0 ? -1 : 3);
    ASSERT_EQ(ba.size(), bb.size());
    for (size_t i = 0; i < ba.size(); ++i) {
      EXPECT_EQ(ba[i].ids, bb[i].ids);
      EXPECT_EQ(ba[i].images, bb[i].images);
      EXPECT_EQ(ba[i].images_aug, bb[i].images_aug);
      EXPECT_EQ(ba[i].K, bb[i].K);
    }
  }
  EXPECT_NE(epoch(la, 0, 1)[0].ids, epoch(la, 1, 1)[0].ids);  // a new shuffle per epoch
  EXPECT_NE(epoch(la, 0, 1)[0].ids, epoch(lc, 0, 1)[0].ids);  // and per seed
  // Starting a new epoch in the middle of one is fine.
  la.start_epoch(3);
  Batch x;
  ASSERT_TRUE(la.next(x));
  la.start_epoch(3);
  Batch y;
  ASSERT_TRUE(la.next(y));
  EXPECT_EQ(x.images_aug, y.images_aug);
}

// Flipped snippets are the mirror image of the unflipped ones, with cx' = W - 1 - cx; the
// unaugmented images (for the loss) are flipped too but carry no colour change.
TEST_F(DataLoader, FlipUpdatesIntrinsics) {
  LoaderConfig on = config(), off = config();
  off.augment = false;
  Loader la(on), lo(off);
  const KittiCalib k = read_kitti_calib((*root_ / "2011_09_26").string());
  const auto A = epoch(la, 0, 8), O = epoch(lo, 0, 8);
  ASSERT_EQ(A.size(), O.size());
  const int H = 64, W = 192;
  const size_t frame = 3 * H * W;
  int flipped = 0, plain = 0;
  for (size_t bi = 0; bi < A.size(); ++bi)
    for (int s = 0; s < 4; ++s) {
      ASSERT_EQ(A[bi].ids[s], O[bi].ids[s]);
      const float* ka = &A[bi].K[s * 9];
      const float* ko = &O[bi].K[s * 9];
      // Without augmentation: K of the camera at 64 x 192 (the generated size): P_rect's.
      const Eigen::Matrix3d kr = k.K_rect(parse_id(O[bi].ids[s]).cam());
      for (int i = 0; i < 9; ++i) ASSERT_FLOAT_EQ(ko[i], static_cast<float>(kr(i / 3, i % 3)));
      EXPECT_EQ(O[bi].images, O[bi].images_aug);
      const bool flip = ka[2] != ko[2];
      for (int f = 0; f < 3; ++f) {
        const float* ia = &A[bi].images[(s * 3 + f) * frame];
        const float* io = &O[bi].images[(s * 3 + f) * frame];
        for (int c = 0; c < 3; ++c)
          for (int y = 0; y < H; y += 7)
            for (int x = 0; x < W; x += 5)
              ASSERT_EQ(ia[(c * H + y) * W + x], io[(c * H + y) * W + (flip ? W - 1 - x : x)]);
      }
      EXPECT_EQ(ka[0], ko[0]);
      EXPECT_EQ(ka[4], ko[4]);
      EXPECT_EQ(ka[5], ko[5]);
      if (flip) {
        ++flipped;
        EXPECT_FLOAT_EQ(ka[2], static_cast<float>(W - 1 - ko[2]));
      } else {
        ++plain;
      }
    }
  EXPECT_GT(flipped, 3);
  EXPECT_GT(plain, 3);
}

TEST_F(DataLoader, PhotometricAugmentation) {
  // x -> clip(x^gamma * brightness * colour_c), one draw for the snippet.
  AugmentParams p;
  p.gamma = 1.2f;
  p.brightness = 1.5f;
  p.color[0] = 0.9f;
  p.color[1] = 1.0f;
  p.color[2] = 1.1f;
  const size_t plane = 1000;
  std::vector<float> in(3 * plane), out(3 * plane);
  for (size_t i = 0; i < in.size(); ++i) in[i] = static_cast<float>(i % plane) / (plane - 1) * 0.999f + 1e-4f * (i / plane);
  in[0] = 0.0f;
  in[1] = 1e-5f;
  apply_photometric(in.data(), out.data(), plane, p);
  for (int c = 0; c < 3; ++c)
    for (size_t i = 0; i < plane; ++i)
      ASSERT_NEAR(out[c * plane + i], std::min(1.0, std::pow(in[c * plane + i], 1.2) * 1.5 * p.color[c]), 2e-5) << i;
  // Draws stay in the paper's ranges and flip about half the time.
  int flips = 0;
  for (uint64_t k = 0; k < 2000; ++k) {
    AugmentParams d = draw_augmentation(k);
    flips += d.flip;
    ASSERT_TRUE(d.gamma >= 0.8f && d.gamma <= 1.2f);
    ASSERT_TRUE(d.brightness >= 0.5f && d.brightness <= 2.0f);
    for (float c : d.color) ASSERT_TRUE(c >= 0.8f && c <= 1.2f);
  }
  EXPECT_NEAR(flips, 1000, 120);
}

TEST_F(DataLoader, StaticFramesFiltered) {
  const auto stood = static_frames();
  ASSERT_GE(stood.size(), 6u) << "the generated drives should stop";
  Loader l(config());
  EXPECT_GT(l.dropped_static(), 0u);
  std::set<std::pair<std::string, int64_t>> targets;
  for (const auto& id : l.sample_ids()) {
    const SplitEntry e = parse_id(id);
    targets.insert({e.folder, e.frame});
    EXPECT_FALSE(stood.count({e.folder, e.frame})) << id << " is a static frame";
  }
  // Frames taken at speed stay (1 px of mean flow at 64 x 192 is about 3 m/s here), except
  // at the ends, which lack a neighbour.
  const auto fast = static_frames(true);
  size_t fast_in_split = 0, kept = 0;
  for (const auto& e : read_split(ds_->train_split)) {
    if (!fast.count({e.folder, e.frame})) continue;
    ++fast_in_split;
    kept += targets.count({e.folder, e.frame});
  }
  EXPECT_GT(fast_in_split, 60u);
  EXPECT_GT(kept, fast_in_split * 8 / 10) << kept << " of " << fast_in_split;
  // Neighbours come from the filtered list: no two frames of a snippet are the same picture.
  Batch b;
  l.start_epoch(0);
  const size_t frame = 3 * 64 * 192;
  while (l.next(b))
    for (int s = 0; s < 4; ++s)
      for (int f = 0; f + 1 < 3; ++f) {
        const float* p = &b.images[(s * 3 + f) * frame];
        const float* q = p + frame;
        double diff = 0;
        for (size_t i = 0; i < frame; ++i) diff += std::abs(p[i] - q[i]);
        EXPECT_GT(diff / frame, 0.004) << b.ids[s];
      }
  // The cached result is the computed one.
  LoaderConfig fresh = config();
  fresh.cache_dir = (*root_ / "cache_fresh").string();
  Loader lf(fresh);
  EXPECT_EQ(lf.sample_ids(), l.sample_ids());
  EXPECT_FALSE(fs::is_empty(fresh.cache_dir));
  LoaderConfig nf = config();
  nf.filter_static = false;
  Loader all(nf);
  EXPECT_EQ(all.dropped_static(), 0u);
  EXPECT_GT(all.size(), l.size());
}

TEST_F(DataLoader, ResizeScalesIntrinsics) {
  LoaderConfig c = config();
  c.height = 32;
  c.width = 96;
  c.augment = false;
  Loader l(c);
  Batch b;
  ASSERT_TRUE(l.next(b));
  EXPECT_EQ(b.H, 32);
  const Eigen::Matrix3d kr = read_kitti_calib((*root_ / "2011_09_26").string()).K_rect(parse_id(b.ids[0]).cam());
  const Eigen::Matrix3d want = scale_intrinsics(kr, 0.5, 0.5);
  EXPECT_FLOAT_EQ(b.K[0], static_cast<float>(kr(0, 0) / 2));
  EXPECT_FLOAT_EQ(b.K[2], static_cast<float>(0.5 * (kr(0, 2) + 0.5) - 0.5));
  EXPECT_FLOAT_EQ(b.K[5], static_cast<float>(want(1, 2)));
  EXPECT_FLOAT_EQ(b.K[8], 1.0f);
}

// Images converted to .jpg at another size: K follows the file's size (scaled from S_rect).
TEST_F(DataLoader, JpegsOfAnotherSize) {
  const fs::path other = *root_ / "converted";
  const std::string drive = ds_->train_drives[0];
  fs::create_directories(other / "2011_09_26");
  for (const char* f : {"calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"})
    fs::copy_file(*root_ / "2011_09_26" / f, other / "2011_09_26" / f, fs::copy_options::overwrite_existing);
  for (int cam : {2, 3})
    for (const FrameFile& f : list_frame_files((*root_ / drive / ("image_0" + std::to_string(cam)) / "data").string())) {
      cv::Mat img = load_image_u8(f.path), big;
      cv::resize(img, big, cv::Size(300, 100), 0, 0, cv::INTER_LINEAR);
      save_image((other / drive / ("image_0" + std::to_string(cam)) / "data" / (frame_name(f.index) + ".jpg")).string(), big);
    }
  std::vector<SplitEntry> entries;
  for (const auto& e : read_split(ds_->train_split))
    if (e.folder == drive) entries.push_back(e);
  write_split((other / "train.txt").string(), entries);
  LoaderConfig c = config();
  c.root = other.string();
  c.split_file = (other / "train.txt").string();
  c.augment = false;
  Loader l(c);
  ASSERT_GT(l.size(), 4u);
  Batch b;
  ASSERT_TRUE(l.next(b));
  // Enlarging to 300 x 100 and shrinking back to 192 x 64 gives the original K.
  const Eigen::Matrix3d kr = read_kitti_calib((other / "2011_09_26").string()).K_rect(parse_id(b.ids[0]).cam());
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(b.K[i], kr(i / 3, i % 3), 1e-4) << i;
}

TEST_F(DataLoader, CityscapesSequences) {
  LoaderConfig c = config();
  c.format = "cityscapes";
  c.root = ds_->cityscapes_root;
  c.split_file = "";
  c.augment = false;
  c.batch = 2;
  Loader l(c);
  ASSERT_GT(l.size(), 5u);
  EXPECT_LE(l.size(), 28u);
  Batch b;
  ASSERT_TRUE(l.next(b));
  EXPECT_EQ(b.H, 64);
  // The hood crop keeps K; the 192 x 72 crop is resized to 192 x 64.
  const auto seqs = list_cityscapes_sequences(ds_->cityscapes_root, "train");
  const Eigen::Matrix3d k = scale_intrinsics(read_cityscapes_camera(seqs[0].camera).K(), 1.0, 64.0 / 72.0);
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(b.K[i], k(i / 3, i % 3), 1e-4) << i;
  EXPECT_EQ(b.ids[0].substr(0, 22), "gencity/gencity_000000");
}

TEST_F(DataLoader, ClearErrors) {
  LoaderConfig c = config();
  const std::string bad = (*root_ / "bad_split.txt").string();
  write_text_file(bad, ds_->train_drives[0] + " 9999 l\n");
  c.split_file = bad;
  try {
    Loader l(c);
    FAIL() << "no error";
  } catch (const vkdba::Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad_split.txt"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("0000009999"), std::string::npos) << e.what();
  }
  write_text_file(bad, "");
  EXPECT_THROW(Loader{c}, vkdba::Error);
  c.split_file = ds_->train_split;
  c.snippet = 4;
  EXPECT_THROW(Loader{c}, vkdba::Error);
  c.snippet = 3;
  c.root = (*root_ / "nowhere").string();
  EXPECT_THROW(Loader{c}, vkdba::Error);
}
