// vkdba-test: cpu-only
// Datasets on disk: the split index (files found from the split alone, per-date calibration,
// missing frames, the ends of videos, its cache, odometry), the loader fed from it against the
// loader that lists the drives, the shipped splits and the lidar ground-truth cache.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "host/common/error.h"
#include "host/data/frame_index.h"
#include "host/data/gen/dataset.h"
#include "host/data/intrinsics.h"
#include "host/data/kitti_calib.h"
#include "host/data/kitti_raw.h"
#include "host/data/loader.h"
#include "host/data/odometry.h"
#include "host/data/source.h"
#include "host/data/split.h"
#include "host/data/text.h"
#include "host/eval/dataset_eval.h"

using namespace vkdba;
using namespace vkdba::data;
namespace fs = std::filesystem;

namespace {

constexpr const char* kDateA = "2011_09_26";
constexpr const char* kDateB = "2011_09_30";

// Date A at 40x132 with odometry 09, date B (another size, so another K) at 38x126, one tree;
// 12 frames a drive.
class FrameIndexTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    base_ = new fs::path(fs::temp_directory_path() / ("vkdba_test_index_" + std::to_string(getpid())));
    fs::remove_all(*base_);
    GenerateConfig a;
    a.out = (*base_ / "kitti").string();
    a.seed = 4;
    a.height = 40;
    a.width = 132;
    a.drives = 1;
    a.frames = 12;
    a.test_drives = 1;
    a.test_frames = 6;
    a.test_list_per_drive = 3;
    a.odometry_sequences = {"09"};
    a.odometry_frames = 8;
    a.progress = false;
    GenerateConfig b = a;
    b.out = (*base_ / "b").string();
    b.date = kDateB;
    b.height = 38;
    b.width = 126;
    b.odometry_sequences = {};
    const GeneratedDataset da = generate_dataset(a), db = generate_dataset(b);
    fs::copy(*base_ / "b" / kDateB, *base_ / "kitti" / kDateB, fs::copy_options::recursive);
    std::string train = read_text_file(da.train_split) + read_text_file(db.train_split);
    write_text_file(split_file(), train);
  }
  static void TearDownTestSuite() {
    fs::remove_all(*base_);
    delete base_;
  }
  static std::string root() { return (*base_ / "kitti").string(); }
  static std::string split_file() { return (*base_ / "train_files.txt").string(); }
  static std::string write_list(const std::string& name, const std::string& text) {
    const std::string p = (*base_ / name).string();
    write_text_file(p, text);
    return p;
  }
  static IndexConfig config(const std::string& split) {
    IndexConfig c;
    c.root = root();
    c.split_file = split;
    c.progress = false;
    return c;
  }
  static LoaderConfig loader_config() {
    LoaderConfig c;
    c.root = root();
    c.split_file = split_file();
    c.height = 40;
    c.width = 48;
    c.batch = 2;
    c.seed = 3;
    c.filter_static = false;
    return c;
  }
  static std::string drive(const char* date, int n) { return drive_folder(date, n); }  // "date/date_drive_n_sync"
  static fs::path* base_;
};
fs::path* FrameIndexTest::base_ = nullptr;

Eigen::Matrix3d date_K(const std::string& root, const char* date, int cam) {
  return read_kitti_calib((fs::path(root) / date).string()).K_rect(cam);
}

}  // namespace

TEST_F(FrameIndexTest, EachDateHasItsOwnCalibration) {
  const FrameIndex idx = build_frame_index(config(split_file()));
  ASSERT_EQ(idx.clips.size(), 4u);  // one training drive per date, both cameras
  EXPECT_EQ(idx.skipped, 0u);
  const Eigen::Matrix3d KA = date_K(root(), kDateA, 2), KB = date_K(root(), kDateB, 2);
  EXPECT_GT((KA - KB).norm(), 1.0);  // another image size: another focal length
  for (const IndexClip& c : idx.clips) {
    const bool b = c.name.rfind(kDateB, 0) == 0;
    EXPECT_TRUE(c.K.isApprox(date_K(root(), b ? kDateB : kDateA, c.side == 'r' ? 3 : 2), 1e-12)) << c.name;
    for (const auto& p : c.paths) {
      if (p.empty()) continue;
      EXPECT_TRUE(fs::exists(p)) << p;
    }
  }
  // The loader's K at the network's size: the frame's own date's, scaled by the pixel-centre rule.
  LoaderConfig lc = loader_config();
  lc.augment = false;
  lc.index = std::make_shared<FrameIndex>(idx);
  Loader l(lc);
  l.start_epoch(0);
  Batch batch;
  int seen_b = 0;
  while (l.next(batch))
    for (int i = 0; i < batch.B; ++i) {
      const SplitEntry e = parse_split(batch.ids[static_cast<size_t>(i)], "id").front();
      const bool b = e.folder.rfind(kDateB, 0) == 0;
      seen_b += b;
      const Eigen::Matrix3d K = b ? date_K(root(), kDateB, e.cam()) : date_K(root(), kDateA, e.cam());
      const Eigen::Matrix3d want = scale_intrinsics(K, 48.0 / (b ? 126 : 132), 40.0 / (b ? 38 : 40));
      for (int k = 0; k < 9; ++k)
        EXPECT_NEAR(batch.K[static_cast<size_t>(i) * 9 + static_cast<size_t>(k)], want(k / 3, k % 3), 1e-4)
            << e.id() << " K[" << k << "]";
    }
  EXPECT_GT(seen_b, 0);
}

TEST_F(FrameIndexTest, LoaderFromTheIndexEqualsTheLoaderThatListsDrives) {
  LoaderConfig listing = loader_config(), indexed = loader_config();
  indexed.index = std::make_shared<FrameIndex>(build_frame_index(config(split_file())));
  Loader a(listing), b(indexed);
  ASSERT_EQ(a.sample_ids(), b.sample_ids());
  ASSERT_EQ(a.dropped_edge(), b.dropped_edge());
  a.start_epoch(1);
  b.start_epoch(1);
  Batch x, y;
  int n = 0;
  while (a.next(x)) {
    ASSERT_TRUE(b.next(y));
    EXPECT_EQ(x.ids, y.ids);
    EXPECT_EQ(x.images, y.images);
    EXPECT_EQ(x.images_aug, y.images_aug);
    EXPECT_EQ(x.K, y.K);
    ++n;
  }
  EXPECT_FALSE(b.next(y));
  EXPECT_GT(n, 5);
}

TEST_F(FrameIndexTest, MissingFramesAreNamedAndCountedOrSkipped) {
  // Seven centres past the end of a 12-frame drive (by its timestamps), and one good entry.
  std::string text = drive(kDateA, 1) + " 5 l\n";
  for (int f = 100; f < 107; ++f) text += drive(kDateA, 1) + " " + std::to_string(f) + " l\n";
  const std::string list = write_list("missing.txt", text);
  try {
    build_frame_index(config(list));
    FAIL() << "accepted a split with missing frames";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("7 missing frames (7 of 8 entries need them)"), std::string::npos) << m;
    EXPECT_NE(m.find("image_02/data/0000000100.png"), std::string::npos) << m;
    EXPECT_NE(m.find("image_02/data/0000000104.png"), std::string::npos) << m;
    EXPECT_EQ(m.find("0000000105.png"), std::string::npos) << "names only the first five: " << m;
    EXPECT_NE(m.find("--skip-missing"), std::string::npos) << m;
  }
  IndexConfig c = config(list);
  c.skip_missing = true;
  const FrameIndex idx = build_frame_index(c);
  EXPECT_EQ(idx.skipped, 7u);
  ASSERT_EQ(idx.clips.size(), 1u);
  ASSERT_EQ(idx.clips[0].centres.size(), 1u);
  EXPECT_EQ(idx.clips[0].centres[0].first, 5);
}

TEST_F(FrameIndexTest, AFileMissingInsideAVideoIsAMissingFrame) {
  // A copy of date B's drive without one image: its neighbours' snippets miss it.
  const fs::path copy = *base_ / "holes";
  fs::remove_all(copy);
  fs::copy(root(), copy, fs::copy_options::recursive);
  const fs::path gone = copy / drive(kDateB, 1) / "image_02" / "data" / "0000000006.png";
  ASSERT_TRUE(fs::remove(gone));
  IndexConfig c = config(write_list("holes.txt", drive(kDateB, 1) + " 5 l\n" + drive(kDateB, 1) + " 8 l\n"));
  c.root = copy.string();
  try {
    build_frame_index(c);
    FAIL() << "accepted a missing image";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(gone.string() + " (or .jpg)"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("1 missing frame (1 of 2 entries"), std::string::npos) << e.what();
  }
  // The last frame's neighbour is past the video's end: dropped, not missing.
  c.split_file = write_list("end.txt", drive(kDateB, 1) + " 11 l\n" + drive(kDateB, 1) + " 8 l\n");
  const FrameIndex idx = build_frame_index(c);
  EXPECT_EQ(idx.past_end, 1u);
  EXPECT_EQ(idx.skipped, 0u);
  fs::remove_all(copy);
}

TEST_F(FrameIndexTest, JpgFramesAreFound) {
  const fs::path copy = *base_ / "jpg";
  fs::remove_all(copy);
  fs::copy(root(), copy, fs::copy_options::recursive);
  const fs::path png = copy / drive(kDateA, 1) / "image_02" / "data" / "0000000004.png";
  fs::rename(png, fs::path(png).replace_extension(".jpg"));  // the decoder reads the content, not the name
  IndexConfig c = config(write_list("jpg.txt", drive(kDateA, 1) + " 4 l\n"));
  c.root = copy.string();
  const FrameIndex idx = build_frame_index(c);
  ASSERT_EQ(idx.clips.size(), 1u);
  EXPECT_EQ(idx.clips[0].paths[1], fs::path(png).replace_extension(".jpg").string());
  fs::remove_all(copy);
}

TEST_F(FrameIndexTest, TheCacheIsReusedAndLivesOutsideTheDataset) {
  IndexConfig c = config(split_file());
  c.cache_dir = (*base_ / "cache").string();
  const FrameIndex first = build_frame_index(c);
  EXPECT_FALSE(first.from_cache);
  ASSERT_TRUE(fs::exists(first.cache_file));
  EXPECT_EQ(fs::path(first.cache_file).parent_path(), fs::path(c.cache_dir));
  const FrameIndex second = build_frame_index(c);
  EXPECT_TRUE(second.from_cache);
  ASSERT_EQ(first.clips.size(), second.clips.size());
  for (size_t i = 0; i < first.clips.size(); ++i) {
    EXPECT_EQ(first.clips[i].paths, second.clips[i].paths);
    EXPECT_EQ(first.clips[i].centres, second.clips[i].centres);
    EXPECT_EQ(first.clips[i].K, second.clips[i].K);  // exact: written as the shortest exact text
  }
  // A missing frame is looked for again on the next run (it may have been downloaded since).
  const fs::path copy = *base_ / "later";
  fs::remove_all(copy);
  fs::copy(root(), copy, fs::copy_options::recursive);
  const fs::path img = copy / drive(kDateA, 1) / "image_02" / "data" / "0000000005.png";
  const fs::path kept = *base_ / "kept.png";
  fs::rename(img, kept);
  IndexConfig m = c;
  m.root = copy.string();
  m.skip_missing = true;
  EXPECT_GT(build_frame_index(m).skipped, 0u);
  fs::rename(kept, img);
  const FrameIndex found = build_frame_index(m);
  EXPECT_FALSE(found.from_cache);
  EXPECT_EQ(found.skipped, 0u);
  EXPECT_TRUE(build_frame_index(m).from_cache);
  fs::remove_all(copy);
  // A damaged cache is rebuilt, not trusted.
  write_text_file(first.cache_file, "group x\n");
  const FrameIndex third = build_frame_index(c);
  EXPECT_FALSE(third.from_cache);
  EXPECT_EQ(third.clips.size(), first.clips.size());
}

TEST_F(FrameIndexTest, OdometrySequencesByNumber) {
  IndexConfig c = config(write_list("odom.txt", "9 3 l\n09 4 l\n"));
  c.root = (fs::path(root()) / "odometry").string();
  c.format = "odometry";
  const FrameIndex idx = build_frame_index(c);
  ASSERT_EQ(idx.clips.size(), 2u);  // "9" and "09" are kept apart as the split names them
  EXPECT_EQ(idx.clips[0].paths[1], (fs::path(c.root) / "sequences" / "09" / "image_2" / "000003.png").string());
  const OdometryCalib oc = read_odometry_calib((fs::path(c.root) / "sequences" / "09").string());
  EXPECT_EQ(idx.clips[0].K, Eigen::Matrix3d(oc.P[2].block<3, 3>(0, 0)));
  // Sequence 09 has 8 frames (times.txt): centre 7 has no next frame.
  c.split_file = write_list("odom_end.txt", "9 7 l\n9 6 l\n");
  EXPECT_EQ(build_frame_index(c).past_end, 1u);
}

TEST(Splits, TheShippedSplitsAreFound) {
  const std::string eigen = shipped_split("eigen");
  EXPECT_EQ(read_split((fs::path(eigen) / "test_files.txt").string()).size(), 697u);
  const std::string zhou = shipped_split("eigen_zhou");
  EXPECT_EQ(read_split((fs::path(zhou) / "val_files.txt").string()).size(), 4424u);
  try {
    shipped_split("eigen_zhu");
    FAIL() << "accepted an unknown split";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("eigen_zhou"), std::string::npos) << e.what();
  }
  EXPECT_EQ(parse_sequences("9,10", "--sequences"), (std::vector<std::string>{"09", "10"}));
  EXPECT_THROW(parse_sequences("9,,10", "--sequences"), Error);
  EXPECT_THROW(parse_sequences("../09", "--sequences"), Error);
}

TEST_F(FrameIndexTest, LidarGroundTruthCacheGivesTheSameMap) {
  const SplitEntry e = parse_split(drive(kDateB, 1) + " 3 l", "entry").front();
  const KittiCalib calib = read_kitti_calib((fs::path(root()) / kDateB).string());
  const std::string cache = (*base_ / "gt").string();
  const cv::Mat direct = gt_depth_from_velodyne((fs::path(root()) / kDateB).string(),
                                                 fs::path(drive_folder(kDateB, 1)).filename().string(), 3);
  const cv::Mat first = eval::lidar_ground_truth(root(), e, calib, cache);
  ASSERT_GT(cv::countNonZero(direct), 20);
  EXPECT_EQ(cv::norm(first, direct, cv::NORM_INF), 0.0);
  ASSERT_EQ(std::distance(fs::directory_iterator(cache), fs::directory_iterator()), 1);
  const fs::path file = fs::directory_iterator(cache)->path();
  const cv::Mat second = eval::lidar_ground_truth(root(), e, calib, cache);
  EXPECT_EQ(cv::norm(second, direct, cv::NORM_INF), 0.0);
  // A truncated entry is recomputed.
  fs::resize_file(file, fs::file_size(file) / 2);
  EXPECT_EQ(cv::norm(eval::lidar_ground_truth(root(), e, calib, cache), direct, cv::NORM_INF), 0.0);
  EXPECT_GT(fs::file_size(file), 40u);
}

TEST_F(FrameIndexTest, SourcesOnDisk) {
  auto refused = [](const SourceOptions& o, const std::string& want) {
    try {
      disk_source(o);
      ADD_FAILURE() << "accepted; expected: " << want;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(want), std::string::npos) << e.what();
    }
  };
  SourceOptions o;
  o.kind = "kitti";
  o.data = root();
  o.split = root();  // a folder without train_files.txt
  refused(o, (fs::path(root()) / "train_files.txt").string() + " does not exist");
  o.split = split_file();  // one list: no validation
  DatasetSource s = disk_source(o);
  EXPECT_EQ(s.train_split, split_file());
  EXPECT_TRUE(s.val_split.empty());
  EXPECT_FALSE(s.filter_static);
  // Train and test: --split names the training data, the test list is the default (eigen).
  o.testing = true;
  s = disk_source(o);
  EXPECT_EQ(fs::path(s.test_split).filename(), "test_files.txt");
  EXPECT_EQ(fs::path(s.test_split).parent_path().filename(), "eigen");
  // Odometry: the training list from each sequence's times.txt, written to the cache folder.
  SourceOptions q;
  q.kind = "odometry";
  q.data = (fs::path(root()) / "odometry").string();
  q.sequences = {"09"};
  q.cache_dir = (*base_ / "odometry_cache").string();
  s = disk_source(q);
  EXPECT_EQ(s.loader_format, "odometry");
  EXPECT_EQ(fs::path(s.train_split).parent_path(), fs::path(q.cache_dir));
  EXPECT_EQ(read_split(s.train_split).size(), 8u);
  q.static_filter = "on";
  refused(q, "--static-filter on reads whole KITTI raw or Cityscapes videos");
  q.static_filter = "";
  q.data = root();
  refused(q, "has no sequences/ folder");
  SourceOptions c;
  c.kind = "cityscapes";
  c.data = root();
  refused(c, "has no leftImg8bit_sequence/ folder");
  c.data = "/nonexistent/cs";
  refused(c, "--data /nonexistent/cs is not a folder");
}
