// vkdba-test: cpu-only
// Round trip through the generator's files: what the readers get back from a generated
// KITTI raw / odometry / Cityscapes dataset is what the renderer used -- calibration to the
// last digit, lidar points on the rendered surfaces, GT depth by the evaluation convention,
// poses, and known 3D points where the renderer drew them. Also: determinism of the generator.
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Dense>
#include <algorithm>
#include <filesystem>
#include <map>
#include <fstream>
#include <opencv2/core.hpp>

#include "host/common/error.h"
#include "host/data/cityscapes.h"
#include "host/data/gen/dataset.h"
#include "host/data/gen/render.h"
#include "host/data/image_io.h"
#include "host/data/kitti_calib.h"
#include "host/data/kitti_raw.h"
#include "host/data/odometry.h"
#include "host/data/split.h"
#include "host/data/text.h"

using namespace vkdba;
using namespace vkdba::data;
namespace fs = std::filesystem;

namespace {

GenerateConfig small_config(const std::string& out) {
  GenerateConfig c;
  c.out = out;
  c.seed = 7;
  c.height = 64;
  c.width = 192;
  c.drives = 1;
  c.frames = 45;
  c.scene.min_stop_frames = 40;  // a stop even in this short drive: the forced one at 1.8-2.4 s
  c.scene.stop_interval_s = 100; // (no natural stop, which could come too late to stand) ...
  c.scene.speed_min = 6;         // ... slow enough to brake (<= 2.7 s) and stand (>= 0.8 s) in 4.4 s
  c.scene.speed_max = 7;
  c.test_drives = 1;
  c.test_frames = 10;
  c.test_list_per_drive = 4;
  c.odometry_sequences = {"09"};
  c.odometry_frames = 12;
  c.cityscapes_sequences = 1;
  c.lidar_noise_m = 0.0;
  c.progress = false;
  c.threads = 2;
  return c;
}

std::vector<Eigen::Matrix4d> read_exact_poses(const std::string& path) {
  std::vector<Eigen::Matrix4d> out;
  std::ifstream in(path);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  while (in >> T(0, 0)) {
    for (int k = 1; k < 12; ++k) in >> T(k / 4, k % 4);
    out.push_back(T);
  }
  return out;
}

class DataRoundTrip : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new fs::path(fs::temp_directory_path() / ("vkdba_test_roundtrip_" + std::to_string(getpid())));
    fs::remove_all(*root_);
    cfg_ = new GenerateConfig(small_config(root_->string()));
    ds_ = new GeneratedDataset(generate_dataset(*cfg_));
  }
  static void TearDownTestSuite() {
    fs::remove_all(*root_);
    delete root_;
    delete cfg_;
    delete ds_;
  }
  static std::string date_dir() { return (*root_ / cfg_->date).string(); }
  static std::string drive_dir(int i = 0) { return (*root_ / ds_->train_drives.at(i)).string(); }
  static fs::path* root_;
  static GenerateConfig* cfg_;
  static GeneratedDataset* ds_;
};
fs::path* DataRoundTrip::root_ = nullptr;
GenerateConfig* DataRoundTrip::cfg_ = nullptr;
GeneratedDataset* DataRoundTrip::ds_ = nullptr;

// Inverse depth interpolated bilinearly at (u, v) from the four surrounding pixel centres (exact
// on a plane), or -1 when they do not all show object `id`.
double interp_depth(const cv::Mat& depth, const cv::Mat& ids, double u, double v, int id) {
  const int x0 = static_cast<int>(std::floor(u)), y0 = static_cast<int>(std::floor(v));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= depth.cols || y0 + 1 >= depth.rows) return -1;
  const double ax = u - x0, ay = v - y0;
  double inv = 0;
  for (int dy = 0; dy < 2; ++dy)
    for (int dx = 0; dx < 2; ++dx) {
      if (id != ids.at<int>(y0 + dy, x0 + dx)) return -1;
      const double d = depth.at<float>(y0 + dy, x0 + dx);
      if (!(d > 0)) return -1;
      inv += (dx ? ax : 1 - ax) * (dy ? ay : 1 - ay) / d;
    }
  return 1.0 / inv;
}

}  // namespace

TEST_F(DataRoundTrip, LayoutAndCounts) {
  const std::string d = drive_dir();
  const int n = cfg_->frames;
  for (const char* sub : {"image_02/data", "image_03/data"}) EXPECT_EQ(list_frame_files((fs::path(d) / sub).string()).size(), static_cast<size_t>(n));
  EXPECT_EQ(parse_timestamps(read_text_file(d + "/image_02/timestamps.txt"), "ts").size(), static_cast<size_t>(n));
  EXPECT_EQ(parse_timestamps(read_text_file(d + "/velodyne_points/timestamps.txt"), "ts").size(), static_cast<size_t>(n));
  EXPECT_TRUE(fs::exists(d + "/velodyne_points/data/" + frame_name(n - 1) + ".bin"));
  EXPECT_TRUE(fs::exists(d + "/oxts/data/" + frame_name(n - 1) + ".txt"));
  EXPECT_EQ(image_size(kitti_image_path(d, 2, 0)), cv::Size(192, 64));
  EXPECT_EQ(ds_->test_drives.front(), "2011_09_26/2011_09_26_drive_0002_sync");
  auto test = read_split(ds_->test_split);
  EXPECT_EQ(test.size(), 4u);
  for (const auto& e : test) {
    EXPECT_EQ(e.side, 'l');
    EXPECT_EQ(e.folder, ds_->test_drives.front());
  }
  // The Eigen-style line format.
  const std::string first = read_text_file(ds_->test_split).substr(0, 52);
  EXPECT_EQ(first.substr(0, 41), "2011_09_26/2011_09_26_drive_0002_sync 000");
  auto train = read_split(ds_->train_split);
  EXPECT_GT(train.size(), 50u);
  const auto frames = list_odometry_frames(ds_->odometry_root, "09");
  EXPECT_EQ(frames.size(), 12u);
  EXPECT_EQ(fs::path(frames[0]).filename().string(), "000000.png");
  EXPECT_EQ(read_odometry_times(ds_->odometry_root + "/sequences/09/times.txt").size(), 12u);
  EXPECT_TRUE(fs::exists(*root_ / kMarkerFile));
}

TEST_F(DataRoundTrip, CalibrationToTheLastDigit) {
  const KittiCalib want = make_kitti_calib(64, 192);
  const KittiCalib got = read_kitti_calib(date_dir());
  for (int c = 0; c < 4; ++c) {
    EXPECT_EQ(got.cam[c].P_rect, want.cam[c].P_rect);
    EXPECT_EQ(got.cam[c].R_rect, want.cam[c].R_rect);
    EXPECT_EQ(got.cam[c].S_rect, want.cam[c].S_rect);
  }
  EXPECT_EQ(got.R_velo_to_cam, want.R_velo_to_cam);
  EXPECT_EQ(got.T_velo_to_cam, want.T_velo_to_cam);
  EXPECT_EQ(got.R_imu_to_velo, want.R_imu_to_velo);
  EXPECT_EQ(got.T_imu_to_velo, want.T_imu_to_velo);
  EXPECT_EQ(read_text_file(date_dir() + "/calib_cam_to_cam.txt"), format_cam_to_cam(want));
  const OdometryCalib oc = read_odometry_calib(ds_->odometry_root + "/sequences/09");
  for (int c = 0; c < 4; ++c) EXPECT_EQ(oc.P[c], want.cam[c].P_rect);
  ASSERT_TRUE(oc.has_Tr);
  EXPECT_LT((oc.Tr - want.velo_to_rect0()).cwiseAbs().maxCoeff(), 1e-12);
}

// Every lidar point, moved into camera 2 with the calibration files, lies on the surface the
// renderer drew there (inverse depth interpolated between pixel centres; exact on planes).
TEST_F(DataRoundTrip, LidarPointsLieOnRenderedSurfaces) {
  const KittiCalib k = read_kitti_calib(date_dir());
  const Eigen::Matrix4d V = k.velo_to_rect0();
  const Eigen::Vector3d t2 = k.rect_offset(2);
  const Eigen::Matrix3d K = k.K_rect(2);
  const gen::Scene scene = raw_drive_scene(*cfg_, 1, cfg_->frames);
  int checked = 0, good = 0;
  for (int f : {0, 17, 44}) {
    const auto pts = read_velodyne(drive_dir() + "/velodyne_points/data/" + frame_name(f) + ".bin");
    ASSERT_GT(pts.size(), 4000u);
    const gen::RenderOutput r = gen::render_view(scene, f, gen::kitti_camera(k, scene.frames[f].T_world_imu, 2), 1);
    // The written exact depth is the renderer's (to the PNG's 1/256 m).
    const cv::Mat png = load_depth_png(drive_dir() + "/exact/depth_02/" + frame_name(f) + ".png");
    for (int y = 0; y < png.rows; ++y)
      for (int x = 0; x < png.cols; ++x) {
        const float a = r.depth.at<float>(y, x);
        if (a > 0 && a < 255) {
          ASSERT_NEAR(png.at<float>(y, x), a, 0.5 / kDepthPngScale + 1e-4) << x << "," << y;
        }
      }
    for (size_t i = 0; i < pts.size(); i += 4) {
      const Eigen::Vector3d X = (V * Eigen::Vector4d(pts[i], pts[i + 1], pts[i + 2], 1)).head<3>() + t2;
      if (X.z() < 1) continue;
      const Eigen::Vector3d p = K * X;
      const double u = p.x() / p.z(), v = p.y() / p.z();
      const int xi = static_cast<int>(std::lround(u)), yi = static_cast<int>(std::lround(v));
      if (xi < 0 || yi < 0 || xi >= r.depth.cols || yi >= r.depth.rows) continue;
      const double z = interp_depth(r.depth, r.id, u, v, r.id.at<int>(yi, xi));
      if (z < 0) continue;  // an edge between surfaces
      ++checked;
      if (std::abs(z - X.z()) < 1e-3 * X.z() + 1e-3) ++good;
    }
  }
  // Misses: points on thin objects (poles) that fall between pixel centres, and corners.
  EXPECT_GT(checked, 3000);
  EXPECT_GT(good, 0.95 * checked) << good << " of " << checked;
}

// gt_depth_from_velodyne by the field's convention: the value at (i, j) is the lidar x of a point
// projecting to about (i + 1, j + 1) (round, then minus 1), about 0.27 m more than the camera depth
// there (the lidar sits behind the camera).
TEST_F(DataRoundTrip, GtDepthFromVelodyne) {
  const std::string drive = fs::path(drive_dir()).filename().string();
  const gen::Scene scene = raw_drive_scene(*cfg_, 1, cfg_->frames);
  const KittiCalib k = read_kitti_calib(date_dir());
  for (int f : {3, 30}) {
    const cv::Mat gt = gt_depth_from_velodyne(date_dir(), drive, f, 2);
    ASSERT_EQ(gt.size(), cv::Size(192, 64));
    const gen::RenderOutput r = gen::render_view(scene, f, gen::kitti_camera(k, scene.frames[f].T_world_imu, 2), 1);
    int n = 0, close_shifted = 0, close_unshifted = 0;
    std::vector<double> diff;
    for (int y = 0; y + 1 < gt.rows; ++y)
      for (int x = 0; x + 1 < gt.cols; ++x) {
        const float d = gt.at<float>(y, x);
        if (d <= 0) continue;
        ++n;
        const double e1 = r.depth.at<float>(y + 1, x + 1), e0 = r.depth.at<float>(y, x);
        diff.push_back(e1 - d);
        close_shifted += std::abs(e1 - (d - 0.27)) < 0.03 * d;
        close_unshifted += std::abs(e0 - (d - 0.27)) < 0.03 * d;
      }
    EXPECT_GT(n, 1500) << "frame " << f;
    std::nth_element(diff.begin(), diff.begin() + diff.size() / 2, diff.end());
    const double med = diff[diff.size() / 2];
    EXPECT_GT(med, -0.4);
    EXPECT_LT(med, -0.15);
    EXPECT_GT(close_shifted, 0.85 * n);
    EXPECT_GT(close_shifted, close_unshifted);  // the "- 1" is in the convention
  }
}

// Face points of buildings, projected with the calibration and pose files, land where the
// renderer drew that building, at the depth the projection says.
TEST_F(DataRoundTrip, KnownPointsProjectWhereDrawn) {
  const KittiCalib k = read_kitti_calib(date_dir());
  const gen::Scene scene = raw_drive_scene(*cfg_, 1, cfg_->frames);
  const auto poses = read_exact_poses(drive_dir() + "/exact/poses_cam0.txt");
  ASSERT_EQ(poses.size(), static_cast<size_t>(cfg_->frames));
  const Eigen::Matrix4d T_w_r0_first = gen::world_from_rect0(k, scene.frames[0].T_world_imu);
  const Eigen::Matrix<double, 3, 4> P2 = k.cam[2].P_rect;
  int matched = 0, wrong = 0;
  for (int f : {0, 10, 25, 40}) {
    const Eigen::Matrix4d T_r0_w = (T_w_r0_first * poses[f]).inverse();
    const gen::RenderOutput r = gen::render_view(scene, f, gen::kitti_camera(k, scene.frames[f].T_world_imu, 2), 1);
    const Eigen::Vector3d C = (T_r0_w.inverse() * (-k.rect_offset(2)).homogeneous()).head<3>();  // camera 2
    for (const auto& o : scene.statics) {
      if (o.mat != gen::Material::Facade) continue;
      for (int face = 0; face < 4; ++face)
        for (double a : {-0.5, 0.0, 0.5})
          for (double zf : {-0.6, 0.0, 0.6}) {
            Eigen::Vector3d l = Eigen::Vector3d::Zero();
            const int ax = face / 2, other = 1 - ax;
            l[ax] = (face % 2 ? -1 : 1) * o.h[ax];
            l[other] = a * o.h[other];
            l[2] = zf * o.h.z();
            const Eigen::Vector3d w = o.c + Eigen::Vector3d(o.cos_yaw * l.x() - o.sin_yaw * l.y(),
                                                            o.sin_yaw * l.x() + o.cos_yaw * l.y(), l.z());
            Eigen::Vector3d n = Eigen::Vector3d::Zero();
            n[ax] = face % 2 ? -1 : 1;
            n = Eigen::Vector3d(o.cos_yaw * n.x() - o.sin_yaw * n.y(), o.sin_yaw * n.x() + o.cos_yaw * n.y(), 0);
            if (n.dot(C - w) <= 0) continue;  // a face turned away: its points are hidden by the building itself
            // A face seen edge-on (more than 75 degrees off its normal) spans many metres per
            // pixel, and its neighbouring pixels show the corner's other face (same id, another
            // plane): the varied world's corners at cross streets and squares are in view.
            if (n.dot(C - w) < 0.25 * (C - w).norm()) continue;
            const Eigen::Vector3d p = P2 * (T_r0_w * w.homogeneous());  // pixel * depth
            if (p.z() < 1) continue;
            const double u = p.x() / p.z(), v = p.y() / p.z();
            const int xi = static_cast<int>(std::lround(u)), yi = static_cast<int>(std::lround(v));
            if (xi < 1 || yi < 1 || xi >= r.id.cols - 1 || yi >= r.id.rows - 1) continue;
            const double zc = p.z();  // P_rect_02's third row is z + t_z: the camera-2 depth
            const double z = interp_depth(r.depth, r.id, u, v, o.id);
            if (z > 0) {
              EXPECT_NEAR(z, zc, 1e-3 * zc + 1e-3) << "building " << o.id << " frame " << f;
              ++matched;
            } else if (r.id.at<int>(yi, xi) != o.id && r.depth.at<float>(yi, xi) > zc * 1.02 + 0.1) {
              ++wrong;  // something farther was drawn where the building should be in front
            }
          }
    }
  }
  EXPECT_GT(matched, 40);
  EXPECT_LE(wrong, matched / 50) << wrong << " points hidden behind nothing";
}

TEST_F(DataRoundTrip, PosesFromOxtsAndOdometryFiles) {
  const KittiCalib k = read_kitti_calib(date_dir());
  const auto exact = read_exact_poses(drive_dir() + "/exact/poses_cam0.txt");
  std::vector<Oxts> packets;
  for (int f = 0; f < cfg_->frames; ++f) packets.push_back(read_oxts(drive_dir() + "/oxts/data/" + frame_name(f) + ".txt"));
  const auto imu = oxts_poses(packets);  // IMU-to-world (Mercator)
  const Eigen::Matrix4d rect0_from_imu = k.velo_to_rect0() * k.imu_to_velo();
  const Eigen::Matrix4d first = imu[0] * rect0_from_imu.inverse();
  double worst_t = 0, worst_r = 0;
  for (int f = 0; f < cfg_->frames; ++f) {
    const Eigen::Matrix4d cam = first.inverse() * imu[f] * rect0_from_imu.inverse();
    worst_t = std::max(worst_t, (cam.topRightCorner<3, 1>() - exact[f].topRightCorner<3, 1>()).norm());
    worst_r = std::max(worst_r, (cam.topLeftCorner<3, 3>() - exact[f].topLeftCorner<3, 3>()).cwiseAbs().maxCoeff());
  }
  EXPECT_LT(worst_t, 1e-4);  // metres
  EXPECT_LT(worst_r, 1e-6);
  EXPECT_GT((exact.back().topRightCorner<3, 1>().norm()), 3.0);  // the car drove (and stood)
  // Odometry poses (printed with 7 digits) against the exact ones.
  const auto odo = read_odometry_poses(ds_->odometry_root + "/poses/09.txt");
  const auto odo_exact = read_exact_poses(ds_->odometry_root + "/exact/09.txt");
  ASSERT_EQ(odo.size(), odo_exact.size());
  EXPECT_TRUE(odo[0].isApprox(Eigen::Matrix4d::Identity(), 1e-12));
  for (size_t i = 0; i < odo.size(); ++i)
    EXPECT_LT((odo[i] - odo_exact[i]).cwiseAbs().maxCoeff(), 1e-6 * (1 + odo_exact[i].cwiseAbs().maxCoeff())) << i;
}

// Frames marked static have exactly the pose of the frame before; the drive has some.
TEST_F(DataRoundTrip, StopsAreExactlyStatic) {
  const auto poses = read_exact_poses(drive_dir() + "/exact/poses_cam0.txt");
  const gen::Scene scene = raw_drive_scene(*cfg_, 1, cfg_->frames);
  int stopped = 0;
  for (size_t i = 1; i < scene.frames.size(); ++i) {
    if (scene.frames[i].moved) {
      EXPECT_NE(poses[i], poses[i - 1]) << i;
      continue;
    }
    ++stopped;
    EXPECT_EQ(poses[i], poses[i - 1]) << i;
  }
  EXPECT_GE(stopped, 3);
}

// No static geometry stands on the road (parked cars keep out of the lanes, everything else
// off the carriageway; buildings behind the sidewalk), so the car never drives through it.
TEST_F(DataRoundTrip, RoadIsClear) {
  const gen::Scene scene = raw_drive_scene(*cfg_, 1, cfg_->frames);
  int buildings = 0, cars = 0;
  for (const auto& o : scene.statics) {
    if (o.mat == gen::Material::Pole || o.mat == gen::Material::Sign) continue;  // on the curb, overhanging lamps
    if (o.mat == gen::Material::Foliage && o.c.z() - o.h.z() - scene.terrain.height(o.c.head<2>()) > 1.8) continue;  // crowns overhang
    // Footprint outline: a box's rotated corners and edge midpoints, a round shape's circle.
    std::vector<Eigen::Vector2d> pts;
    for (int i = 0; i < 16; ++i) {
      if (o.shape == gen::Shape::Box) {
        const double a = i < 8 ? std::cos(i * M_PI / 4) : 0, b = i < 8 ? std::sin(i * M_PI / 4) : 0;
        const double s = std::max(std::abs(a), std::abs(b));
        if (i >= 8) break;
        const Eigen::Vector2d l(a / s * o.h.x(), b / s * o.h.y());
        pts.emplace_back(o.c.x() + o.cos_yaw * l.x() - o.sin_yaw * l.y(), o.c.y() + o.sin_yaw * l.x() + o.cos_yaw * l.y());
      } else {
        pts.emplace_back(o.c.x() + o.h.x() * std::cos(i * M_PI / 8), o.c.y() + o.h.y() * std::sin(i * M_PI / 8));
      }
    }
    double nearest = 1e300, s, d;
    for (const auto& q : pts) nearest = std::min(nearest, scene.path.locate(q, s, d));
    if (o.mat == gen::Material::CarBody || o.mat == gen::Material::CarCabin) {
      ++cars;
      EXPECT_GT(nearest, scene.params.lane_width - 0.3) << "parked car " << o.id << " in a lane";
    } else if (o.mat == gen::Material::Facade) {
      ++buildings;
      EXPECT_GT(nearest, scene.sidewalk_outer() - 0.1) << "building " << o.id << " on the sidewalk";
    } else {
      EXPECT_GT(nearest, scene.road_half_width()) << "object " << o.id << " on the road";
    }
  }
  EXPECT_GT(buildings, 20);
  EXPECT_GT(cars, 10);
}

TEST_F(DataRoundTrip, CityscapesSequence) {
  const auto seqs = list_cityscapes_sequences(ds_->cityscapes_root, "train");
  ASSERT_EQ(seqs.size(), 1u);
  EXPECT_EQ(seqs[0].city, "gencity");
  EXPECT_EQ(seqs[0].frames.size(), 30u);
  const CityscapesCamera cam = read_cityscapes_camera(seqs[0].camera);
  EXPECT_NEAR(cam.fx, 2262.52 * 192 / 2048.0, 1e-9);
  const cv::Mat img = load_image(seqs[0].images[5]);
  EXPECT_EQ(img.size(), cv::Size(192, 96));
  EXPECT_EQ(crop_hood(img).rows, 72);
}

TEST(DataGenerator, DeterministicForASeedAndAnyThreadCount) {
  const fs::path base = fs::temp_directory_path() / ("vkdba_test_det_" + std::to_string(getpid()));
  fs::remove_all(base);
  auto make = [&](const std::string& name, int threads, uint64_t seed) {
    GenerateConfig c = small_config((base / name).string());
    c.frames = 6;
    c.test_frames = 4;
    c.odometry_frames = 3;
    c.cityscapes_sequences = 0;
    c.threads = threads;
    c.seed = seed;
    c.lidar_noise_m = 0.02;
    generate_dataset(c);
  };
  make("a", 1, 3);
  make("b", 2, 3);
  make("c", 2, 4);
  auto files = [&](const std::string& name) {
    std::map<std::string, std::string> m;
    for (const auto& e : fs::recursive_directory_iterator(base / name))
      if (e.is_regular_file()) m[fs::relative(e.path(), base / name).string()] = read_text_file(e.path().string());
    return m;
  };
  const auto a = files("a"), b = files("b"), c = files("c");
  ASSERT_GT(a.size(), 40u);
  EXPECT_EQ(a.size(), b.size());
  for (const auto& [k, v] : a) EXPECT_TRUE(b.count(k) && b.at(k) == v) << k;
  EXPECT_NE(a.at("2011_09_26/2011_09_26_drive_0001_sync/image_02/data/0000000000.png"),
            c.at("2011_09_26/2011_09_26_drive_0001_sync/image_02/data/0000000000.png"));
  // Writing again over a generated folder replaces it; a foreign non-empty folder is refused.
  make("a", 2, 3);
  EXPECT_EQ(files("a"), a);
  fs::create_directories(base / "foreign");
  write_text_file((base / "foreign" / "keep.txt").string(), "mine");
  EXPECT_THROW(make("foreign", 1, 3), vkdba::Error);
  EXPECT_TRUE(fs::exists(base / "foreign" / "keep.txt"));
  fs::remove_all(base);
}

TEST(DataGenerator, DefaultDatasetIsCached) {
  const fs::path base = fs::temp_directory_path() / ("vkdba_test_default_" + std::to_string(getpid()));
  fs::remove_all(base);
  GeneratedDataset d = generate_default_dataset(base.string(), 0, 32, 96);
  EXPECT_FALSE(d.cached);
  EXPECT_EQ(d.test_drives.front(), "2011_09_26/2011_09_26_drive_0002_sync");
  // 100 test frames over 10 drives, none of them a training drive.
  const auto test = read_split(d.test_split);
  EXPECT_EQ(test.size(), 100u);
  EXPECT_EQ(d.test_drives.size(), 10u);
  std::map<std::string, int> per_drive;
  for (const auto& e : test) ++per_drive[e.folder];
  EXPECT_EQ(per_drive.size(), 10u);
  for (const auto& e : read_split(d.train_split)) EXPECT_EQ(per_drive.count(e.folder), 0u) << e.id();
  EXPECT_EQ(d.train_drives.size(), 128u);
  EXPECT_EQ(read_odometry_poses(d.odometry_root + "/poses/09.txt").size(), 60u);
  GeneratedDataset again = generate_default_dataset(base.string(), 0, 32, 96);
  EXPECT_TRUE(again.cached);
  EXPECT_EQ(again.train_split, d.train_split);
  // (How long generation takes is a benchmark's business: docs/data.md has the figures. A time
  // limit here failed a Debug build on a loaded machine at 228 s.)
  // Another size replaces it, and says what it replaced (a run may still be reading it).
  ::testing::internal::CaptureStderr();
  GeneratedDataset other = generate_default_dataset(base.string(), 0, 32, 64);
  const std::string said = ::testing::internal::GetCapturedStderr();
  EXPECT_FALSE(other.cached);
  EXPECT_NE(said.find("another configuration (size 32x96)"), std::string::npos) << said;
  EXPECT_NE(said.find("replacing it with size 32x64"), std::string::npos) << said;
  fs::remove_all(base);
}

TEST(DataGenerator, PhotoTexturesAndKittiSize) {
  const fs::path base = fs::temp_directory_path() / ("vkdba_test_photo_" + std::to_string(getpid()));
  fs::remove_all(base);
  // Two "photos": a checkerboard and stripes.
  fs::create_directories(base / "photos");
  cv::Mat a(64, 96, CV_8UC3), b(80, 80, CV_8UC3);
  for (int y = 0; y < a.rows; ++y)
    for (int x = 0; x < a.cols; ++x) a.at<cv::Vec3b>(y, x) = ((x / 8 + y / 8) % 2) ? cv::Vec3b(200, 40, 40) : cv::Vec3b(30, 30, 160);
  for (int y = 0; y < b.rows; ++y)
    for (int x = 0; x < b.cols; ++x) b.at<cv::Vec3b>(y, x) = (y / 5) % 2 ? cv::Vec3b(240, 240, 240) : cv::Vec3b(20, 90, 20);
  save_image((base / "photos" / "a.png").string(), a);
  save_image((base / "photos" / "b.jpg").string(), b);
  GenerateConfig c = small_config((base / "out").string());
  c.frames = 2;
  c.test_drives = 0;
  c.odometry_sequences = {};
  c.cityscapes_sequences = 0;
  c.write_lidar = false;
  c.scene.texture_dir = (base / "photos").string();
  c.scene.photo_texture_prob = 1.0;
  generate_dataset(c);
  const gen::Scene s = raw_drive_scene(c, 1, c.frames);
  ASSERT_EQ(s.photos.size(), 2u);
  int photo = 0;
  for (const auto& o : s.statics) photo += o.mat == gen::Material::Facade && o.photo >= 0;
  EXPECT_GT(photo, 10);
  GenerateConfig plain = c;
  plain.out = (base / "plain").string();
  plain.scene.texture_dir.clear();
  generate_dataset(plain);
  const std::string f = "/2011_09_26/2011_09_26_drive_0001_sync/image_02/data/0000000000.png";
  EXPECT_NE(read_text_file(c.out + f), read_text_file(plain.out + f));
  EXPECT_THROW(gen::load_photo_textures((base / "none").string()), vkdba::Error);
  // KITTI's own size: the printed calibration is KITTI's.
  GenerateConfig k = plain;
  k.out = (base / "kitti").string();
  k.height = 375;
  k.width = 1242;
  k.frames = 1;
  k.drives = 1;
  generate_dataset(k);
  EXPECT_EQ(image_size(k.out + f), cv::Size(1242, 375));
  const KittiCalib kc = read_kitti_calib(k.out + "/2011_09_26");
  EXPECT_EQ(kc.cam[2].P_rect(0, 0), 7.215377e+02);
  EXPECT_EQ(kc.cam[3].P_rect(0, 3), -3.395242e+02);
  fs::remove_all(base);
}
