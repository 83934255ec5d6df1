// vkdba-test: cpu-only
// The evaluation drivers on a small KITTI-format dataset written here: a raw drive whose lidar
// sees a wall 10 m ahead, and an odometry sequence whose images encode their frame number.
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <filesystem>

#include <unistd.h>

#include "host/common/error.h"
#include "host/data/image_io.h"
#include "host/data/kitti_calib.h"
#include "host/data/kitti_raw.h"
#include "host/data/odometry.h"
#include "host/data/split.h"
#include "host/data/text.h"
#include "host/eval/drivers.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::eval;
namespace fs = std::filesystem;
using vkdba::testing::TempDir;

namespace {

constexpr int kH = 60, kW = 200;
constexpr double kWall = 10.0;

// One date, one drive, frames 0 and 1; the lidar scans a wall at x = 10 m.
void write_raw_dataset(const fs::path& root) {
  const std::string date = "2011_09_26", drive = date + "_drive_0001_sync";
  data::KittiCalib k;
  for (auto& c : k.cam) {
    c.S_rect = Eigen::Vector2d(kW, kH);
    c.P_rect << 100, 0, kW / 2.0, 0, 0, 100, kH / 2.0, 0, 0, 0, 1, 0;
  }
  // velo (x fwd, y left, z up) -> camera (x right, y down, z fwd).
  k.R_velo_to_cam << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  data::make_dirs((root / date).string());
  data::write_kitti_calib((root / date).string(), k);
  const fs::path d = root / date / drive;
  data::make_dirs((d / "velodyne_points" / "data").string());
  data::make_dirs((d / "image_02" / "data").string());
  for (int f = 0; f < 2; ++f) {
    std::vector<float> pts;
    for (int i = 0; i < 400; ++i) {
      pts.push_back(static_cast<float>(kWall));
      pts.push_back(static_cast<float>(-9.0 + 0.045 * i));     // y left
      pts.push_back(static_cast<float>(-2.5 + 0.0125 * i));    // z up
      pts.push_back(0.5f);
    }
    data::write_velodyne((d / "velodyne_points" / "data" / (data::frame_name(f) + ".bin")).string(), pts);
    data::save_image((d / "image_02" / "data" / (data::frame_name(f) + ".png")).string(),
                     cv::Mat(kH, kW, CV_8UC3, cv::Scalar(100, 50, 20)));
  }
  data::write_split((root / "test_files.txt").string(),
                    {{date + "/" + drive, 0, 'l'}, {date + "/" + drive, 1, 'l'}});
}

Pose ground_truth_pose(int i) {
  Pose p = Pose::Identity();
  p.block<3, 3>(0, 0) = Eigen::AngleAxisd(0.03 * i, Eigen::Vector3d::UnitY()).toRotationMatrix();
  p.block<3, 1>(0, 3) = Eigen::Vector3d(0.2 * std::sin(0.3 * i), 0.01 * i, 1.1 * i);
  return p;
}

// Sequence "09" with n frames; image i has red value i so a predictor can tell frames apart.
void write_odometry(const fs::path& root, int n) {
  const fs::path seq = root / "sequences" / "09";
  data::make_dirs((seq / "image_2").string());
  data::make_dirs((root / "poses").string());
  PoseList gt;
  std::string times;
  for (int i = 0; i < n; ++i) {
    char name[16];
    std::snprintf(name, sizeof name, "%06d.png", i);
    data::save_image((seq / "image_2" / name).string(), cv::Mat(8, 16, CV_8UC3, cv::Scalar(i, 0, 0)));
    gt.push_back(ground_truth_pose(i));
    times += std::to_string(0.1 * i) + "\n";
  }
  data::write_text_file((root / "poses" / "09.txt").string(), data::format_odometry_poses(gt));
  data::write_text_file((seq / "times.txt").string(), times);
}

int frame_index(const cv::Mat& rgb) { return static_cast<int>(std::lround(rgb.at<cv::Vec3f>(0, 0)[0] * 255)); }

}  // namespace

TEST(EvalDrivers, DepthSplit) {
  TempDir dir("drv_depth");
  write_raw_dataset(dir.path);
  const std::string root = dir.path.string(), split = (dir.path / "test_files.txt").string();
  int calls = 0, seen = 0;
  SplitEvalOptions o;
  o.progress = false;
  o.depth.garg_crop = false;  // the wall covers only part of this small image
  o.depth.median_scaling = false;
  o.on_frame = [&](int64_t, const cv::Mat& rgb, const cv::Mat& gt, const cv::Mat& pred) {
    ++seen;
    EXPECT_EQ(rgb.size(), cv::Size(kW, kH));
    EXPECT_EQ(gt.size(), cv::Size(kW, kH));
    EXPECT_GT(cv::countNonZero(gt), 100);
    EXPECT_FALSE(pred.empty());
  };
  // The true depth at quarter resolution: perfect.
  DepthEvalResult r = evaluate_depth_split(root, split, [&](const cv::Mat& rgb) {
    ++calls;
    EXPECT_EQ(rgb.type(), CV_32FC3);
    return cv::Mat(rgb.rows / 4, rgb.cols / 4, CV_32F, cv::Scalar(kWall));
  }, o);
  EXPECT_EQ(calls, 2);
  EXPECT_EQ(seen, 2);
  ASSERT_EQ(r.per_image.size(), 2u);
  EXPECT_NEAR(r.mean.abs_rel, 0.0, 1e-6);
  EXPECT_EQ(r.mean.a1, 1.0);
  // 20% too far, no scaling: abs_rel 0.2, rmse 2.
  o.on_frame = nullptr;
  r = evaluate_depth_split(root, split, [&](const cv::Mat& rgb) {
    return cv::Mat(rgb.size(), CV_32F, cv::Scalar(12.0));
  }, o);
  EXPECT_NEAR(r.mean.abs_rel, 0.2, 1e-6);
  EXPECT_NEAR(r.mean.rmse, 2.0, 1e-5);
  // Monocular (median scaling): any constant is perfect, and the ratio is 10/3.
  o.depth.median_scaling = true;
  o.max_images = 1;
  r = evaluate_depth_split(root, split, [&](const cv::Mat& rgb) {
    return cv::Mat(rgb.size(), CV_32F, cv::Scalar(3.0));
  }, o);
  ASSERT_EQ(r.per_image.size(), 1u);
  EXPECT_NEAR(r.mean.abs_rel, 0.0, 1e-6);
  EXPECT_NEAR(r.scale_median, kWall / 3.0, 1e-5);
  // The same numbers as scoring the lidar depth directly.
  cv::Mat gt = data::gt_depth_from_velodyne((dir.path / "2011_09_26").string(),
                                            "2011_09_26_drive_0001_sync", 0, 2);
  DepthEvalResult direct = evaluate_depth({gt}, {cv::Mat(kH, kW, CV_32F, cv::Scalar(3.0))}, o.depth);
  EXPECT_DOUBLE_EQ(direct.scale_median, r.scale_median);
  // A missing frame names the entry.
  data::write_split(split, {{"2011_09_26/2011_09_26_drive_0001_sync", 7, 'l'}});
  EXPECT_THROW(evaluate_depth_split(root, split, [](const cv::Mat& m) { return m; }, o), Error);
}

TEST(EvalDrivers, PoseOdometry) {
  TempDir dir("drv_pose");
  const int n = 9;
  write_odometry(dir.path, n);
  const std::string root = dir.path.string();
  std::vector<int> firsts;
  // A perfect monocular predictor at half scale, seen from its first frame.
  PosePredictor perfect = [&](const std::vector<cv::Mat>& frames) {
    EXPECT_EQ(frames.size(), 5u);
    int f0 = frame_index(frames[0]);
    firsts.push_back(f0);
    std::vector<Eigen::Matrix4d> out;
    for (size_t k = 0; k < frames.size(); ++k) {
      EXPECT_EQ(frame_index(frames[k]), f0 + static_cast<int>(k));
      Pose p = ground_truth_pose(f0).inverse() * ground_truth_pose(frame_index(frames[k]));
      p.block<3, 1>(0, 3) *= 0.5;
      out.push_back(p);
    }
    return out;
  };
  PoseEvalOptions o;
  o.progress = false;
  OdometryEvalResult r = evaluate_pose_odometry(root, "09", perfect, o);
  EXPECT_EQ(firsts, (std::vector<int>{0, 1, 2, 3, 4}));  // N - 4 snippets, stride 1
  ASSERT_EQ(r.ate.ate.size(), 5u);
  EXPECT_NEAR(r.ate.mean, 0.0, 1e-5);  // the pose file holds 7 significant digits
  EXPECT_EQ(r.pred_trajectory.size(), static_cast<size_t>(n));
  EXPECT_EQ(r.times.size(), static_cast<size_t>(n));
  EXPECT_NEAR(alignment_scale(r.gt_trajectory, r.pred_trajectory), 2.0, 1e-5);

  // Standing still everywhere: each snippet's ATE is its gt path length term.
  r = evaluate_pose_odometry(root, "09", [](const std::vector<cv::Mat>& f) {
    return std::vector<Eigen::Matrix4d>(f.size(), Eigen::Matrix4d::Identity());
  }, o);
  PoseList gt = data::read_odometry_poses((dir.path / "poses" / "09.txt").string());
  for (int s = 0; s < 5; ++s) {
    PoseList g = relative_to_first(PoseList(gt.begin() + s, gt.begin() + s + 5));
    double sum = 0;
    for (const auto& p : g) sum += p.block<3, 1>(0, 3).squaredNorm();
    EXPECT_NEAR(r.ate.ate[s], std::sqrt(sum) / 5, 1e-12);
  }
  auto files = write_odometry_trajectories(r, (dir.path / "out").string());
  ASSERT_EQ(files.size(), 3u);
  EXPECT_EQ(read_kitti_trajectory(files[0]).size(), static_cast<size_t>(n));
  std::vector<double> ts;
  EXPECT_EQ(read_tum_trajectory(files[1], &ts).size(), static_cast<size_t>(n));
  EXPECT_NEAR(ts[3], 0.3, 1e-9);
  nlohmann::json j = to_json(r);
  EXPECT_EQ(j["sequence"], "09");
  EXPECT_EQ(j["num_snippets"], 5);
  // Wrong pose count from the predictor is an error naming the snippet.
  EXPECT_THROW(evaluate_pose_odometry(root, "09", [](const std::vector<cv::Mat>&) {
    return std::vector<Eigen::Matrix4d>(3, Eigen::Matrix4d::Identity());
  }, o), Error);
}
