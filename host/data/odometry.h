#pragma once
// KITTI odometry: <root>/sequences/XX/{image_2/<6 digits>.png, times.txt, calib.txt} and
// <root>/poses/XX.txt (12 numbers a line: row-major 3x4 camera-0-to-world).
#include <Eigen/Core>
#include <array>
#include <string>
#include <string_view>
#include <vector>

namespace vkdba::data {

std::vector<Eigen::Matrix4d> parse_odometry_poses(std::string_view text, const std::string& source);
std::vector<Eigen::Matrix4d> read_odometry_poses(const std::string& path);
std::string format_odometry_poses(const std::vector<Eigen::Matrix4d>& poses);

struct OdometryCalib {
  std::array<Eigen::Matrix<double, 3, 4>, 4> P;  // P0 .. P3
  Eigen::Matrix4d Tr = Eigen::Matrix4d::Identity();  // velodyne -> camera 0 (rectified)
  bool has_Tr = false;
};
OdometryCalib parse_odometry_calib(std::string_view text, const std::string& source);
// path: a calib.txt, or a sequence folder holding one.
OdometryCalib read_odometry_calib(const std::string& path);
std::string format_odometry_calib(const OdometryCalib& c);

std::vector<double> parse_odometry_times(std::string_view text, const std::string& source);
std::vector<double> read_odometry_times(const std::string& path);

// Sorted image paths of <root>/sequences/<seq>/image_<cam>/ (png or jpg).
std::vector<std::string> list_odometry_frames(const std::string& root, const std::string& seq, int cam = 2);

}  // namespace vkdba::data
