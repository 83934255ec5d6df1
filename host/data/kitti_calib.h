#pragma once
// KITTI raw calibration: calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt of
// a date folder. Values are kept exactly as read (doubles of the printed decimals).
#include <Eigen/Core>
#include <array>
#include <string>
#include <string_view>

namespace vkdba::data {

struct KittiCamCalib {
  Eigen::Vector2d S = Eigen::Vector2d::Zero();        // raw image size (w, h)
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();    // raw intrinsics
  Eigen::Matrix<double, 5, 1> D = Eigen::Matrix<double, 5, 1>::Zero();  // distortion
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();    // rotation to camera 0
  Eigen::Vector3d T = Eigen::Vector3d::Zero();        // translation to camera 0
  Eigen::Vector2d S_rect = Eigen::Vector2d::Zero();   // rectified size (w, h)
  Eigen::Matrix3d R_rect = Eigen::Matrix3d::Identity();
  Eigen::Matrix<double, 3, 4> P_rect = Eigen::Matrix<double, 3, 4>::Zero();
  bool has_raw = false;  // S, K, D, R, T were present (they are optional)
};

struct KittiCalib {
  std::string cam_calib_time;
  double corner_dist = 0;
  std::array<KittiCamCalib, 4> cam;  // 00 .. 03

  std::string velo_calib_time;
  Eigen::Matrix3d R_velo_to_cam = Eigen::Matrix3d::Identity();
  Eigen::Vector3d T_velo_to_cam = Eigen::Vector3d::Zero();
  Eigen::Vector2d delta_f = Eigen::Vector2d::Zero(), delta_c = Eigen::Vector2d::Zero();

  std::string imu_calib_time;
  Eigen::Matrix3d R_imu_to_velo = Eigen::Matrix3d::Identity();
  Eigen::Vector3d T_imu_to_velo = Eigen::Vector3d::Zero();
  bool has_imu = false;  // calib_imu_to_velo.txt was present

  Eigen::Matrix4d velo_to_cam() const;    // [R|T] of velo_to_cam, 4x4
  Eigen::Matrix4d imu_to_velo() const;
  Eigen::Matrix4d velo_to_rect0() const;  // R_rect_00 (padded to 4x4) * velo_to_cam
  // P = P_rect_0c * R_rect_00 * [R|T]_velo_to_cam: lidar point -> pixel of camera c.
  Eigen::Matrix<double, 3, 4> velo_to_image(int c) const;
  Eigen::Matrix3d K_rect(int c) const;       // left 3x3 of P_rect_0c
  Eigen::Vector3d rect_offset(int c) const;  // t with P_rect_0c = K_rect [I | t]
  int width(int c) const;                    // from S_rect_0c
  int height(int c) const;
};

// From the three texts; `dir` names the date folder in messages. imu_to_velo may be empty
// (has_imu = false).
KittiCalib parse_kitti_calib(std::string_view cam_to_cam, std::string_view velo_to_cam,
                             std::string_view imu_to_velo, const std::string& dir);
KittiCalib read_kitti_calib(const std::string& date_dir);

// Writers in KITTI's own style ("%e", single spaces), so reading them back gives the same doubles
// whenever the values already have 7 significant digits.
std::string format_cam_to_cam(const KittiCalib& c);
std::string format_velo_to_cam(const KittiCalib& c);
std::string format_imu_to_velo(const KittiCalib& c);
void write_kitti_calib(const std::string& date_dir, const KittiCalib& c);

}  // namespace vkdba::data
