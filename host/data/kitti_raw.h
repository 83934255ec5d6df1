#pragma once
// KITTI raw drives: frame files, lidar scans, ground-truth depth from the lidar, OXTS packets,
// timestamps. Layout: <root>/<date>/<date>_drive_<NNNN>_sync/{image_02,image_03,velodyne_points,oxts}.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "host/data/kitti_calib.h"

namespace vkdba::data {

std::string frame_name(int64_t index, int digits = 10);  // "0000000069"

// Image files of a folder named by number (".png", ".jpg", ".jpeg"), sorted by number.
struct FrameFile {
  int64_t index;
  std::string path;
};
std::vector<FrameFile> list_frame_files(const std::string& dir);
// <drive_dir>/image_0<cam>/data/<10 digits>.png (or .jpg); Error naming the path if neither.
std::string kitti_image_path(const std::string& drive_dir, int cam, int64_t frame);

// Lidar scan: rows of float32 (x forward, y left, z up, reflectance). A file whose size is not a
// multiple of 16 bytes is an error naming the file and its size.
std::vector<float> read_velodyne(const std::string& path);
std::vector<float> parse_velodyne(const void* data, size_t bytes, const std::string& source);
void write_velodyne(const std::string& path, const std::vector<float>& xyzr);

// The evaluation convention (SfMLearner/Monodepth2): P = P_rect_0c * R_rect_00 * [R|T]_velo_to_cam,
// lidar x >= 0, u = round-half-to-even(u) - 1 (and v), 0 <= u < W, 0 <= v < H with W, H from
// S_rect_0c, the nearest point wins, the depth stored is the lidar x. CV_32F, 0 = no value.
cv::Mat gt_depth_from_points(const KittiCalib& calib, const float* xyzr, size_t n_points, int cam = 2);
// drive_dir: a path, or a folder name inside date_dir.
cv::Mat gt_depth_from_velodyne(const std::string& date_dir, const std::string& drive_dir,
                               int64_t frame, int cam = 2);

// One OXTS packet: 30 numbers (lat, lon, alt, roll, pitch, yaw, vn, ve, vf, vl, vu, ax, ay, az,
// af, al, au, wx, wy, wz, wf, wl, wu, pos_accuracy, vel_accuracy, navstat, numsats, posmode,
// velmode, orimode).
struct Oxts {
  std::array<double, 30> v{};
  double lat() const { return v[0]; }
  double lon() const { return v[1]; }
  double alt() const { return v[2]; }
  double roll() const { return v[3]; }
  double pitch() const { return v[4]; }
  double yaw() const { return v[5]; }
};
Oxts parse_oxts(std::string_view text, const std::string& source);
Oxts read_oxts(const std::string& path);
std::string format_oxts(const Oxts& o);
// IMU-to-world poses as the KITTI devkit computes them: Mercator with the scale of the first
// latitude, R = Rz(yaw) Ry(pitch) Rx(roll), translation relative to nothing (absolute Mercator).
std::vector<Eigen::Matrix4d> oxts_poses(const std::vector<Oxts>& packets);
constexpr double kEarthRadius = 6378137.0;

// timestamps.txt: "2011-09-26 13:02:25.964389445" lines; returned as seconds from the first.
std::vector<double> parse_timestamps(std::string_view text, const std::string& source);
std::string format_timestamp(double seconds_of_day, const std::string& date = "2011-09-26");

}  // namespace vkdba::data
