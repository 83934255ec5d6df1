#pragma once
// The generator's CPU ray caster: one ray per sub-pixel against the ground plane and the
// scene's boxes, cylinders and ellipsoids (binned into 8x8-pixel tiles per frame and visited
// near to far), procedural textures, a sun with cast shadows, sky, fog, exposure and sensor
// noise. The simulated lidar casts the rays of a 64-beam scanner against the same geometry.
#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "host/data/gen/scene.h"
#include "host/data/kitti_calib.h"

namespace vkdba::data::gen {

// A pinhole camera: pixel (u, v) looks along R_wc * ((u - cx)/fx, (v - cy)/fy, 1) from C, so
// the ray parameter of a hit is its camera depth z. Camera axes: x right, y down, z forward.
struct CameraView {
  Eigen::Matrix3d R_wc = Eigen::Matrix3d::Identity();
  Eigen::Vector3d C = Eigen::Vector3d::Zero();
  double fx = 100, fy = 100, cx = 50, cy = 50;
  int width = 100, height = 100;
};

// Rectified camera c of the KITTI rig at a vehicle (IMU) pose: cam 0's rectified frame is
// T_world_rect0 = T_world_imu * inv(imu_to_velo) * inv(R_rect_00 * velo_to_cam), and camera c
// sits at -t_c in it (P_rect_0c = K [I | t_c]).
Eigen::Matrix4d world_from_rect0(const KittiCalib& calib, const Eigen::Matrix4d& T_world_imu);
Eigen::Matrix4d world_from_velo(const KittiCalib& calib, const Eigen::Matrix4d& T_world_imu);
CameraView kitti_camera(const KittiCalib& calib, const Eigen::Matrix4d& T_world_imu, int cam);

struct RenderOutput {
  cv::Mat rgb;    // CV_8UC3, RGB
  cv::Mat depth;  // CV_32F camera z of the pixel-centre ray, 0 where it sees sky or fog
  cv::Mat id;     // CV_32S object id at the pixel centre: 0 ground, -1 sky, else Object::id
};
// noise_key seeds the sensor noise (a different key per frame and camera).
RenderOutput render_view(const Scene& scene, int frame, const CameraView& view, uint64_t noise_key);

struct LidarParams {
  double fov_deg = 360;           // horizontal field, centred on the lidar's forward axis
  double azimuth_step_deg = 0.18;
  double max_range = 120;
  double noise_m = 0.02;          // range noise (standard deviation)
};
// HDL-64E-like beams: 32 from +2 to -8.33 deg (1/3 deg apart), 32 from -8.83 to -24.33 (1/2 deg).
std::vector<double> lidar_elevations_deg();
// Points (x, y, z, reflectance) in the lidar frame.
std::vector<float> lidar_scan(const Scene& scene, int frame, const Eigen::Matrix4d& T_world_velo,
                              const LidarParams& params, uint64_t noise_key);

}  // namespace vkdba::data::gen
