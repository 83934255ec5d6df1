#include "host/data/kitti_calib.h"

#include <Eigen/Dense>
#include <cmath>
#include <filesystem>

#include "host/common/error.h"
#include "host/data/calib_text.h"
#include "host/data/text.h"

namespace vkdba::data {

namespace {

std::string cam_key(const char* base, int c) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%s_%02d", base, c);
  return buf;
}

int checked_size(const CalibText& t, const std::string& key, int i) {
  auto v = t.numbers(key, 2);
  double x = v[static_cast<size_t>(i)];
  if (x < 1 || x > 100000 || x != std::floor(x))
    fail(t.source(), ": key '", key, "' has size ", x, ", expected a positive whole number");
  return static_cast<int>(x);
}

std::string list(const double* p, size_t n) { return fmt_e_list(p, n); }
template <class M>
std::string rowmajor(const M& m) {
  std::vector<double> v;
  for (int r = 0; r < m.rows(); ++r)
    for (int c = 0; c < m.cols(); ++c) v.push_back(m(r, c));
  return list(v.data(), v.size());
}

}  // namespace

Eigen::Matrix4d KittiCalib::velo_to_cam() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = R_velo_to_cam;
  m.topRightCorner<3, 1>() = T_velo_to_cam;
  return m;
}

Eigen::Matrix4d KittiCalib::imu_to_velo() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = R_imu_to_velo;
  m.topRightCorner<3, 1>() = T_imu_to_velo;
  return m;
}

Eigen::Matrix4d KittiCalib::velo_to_rect0() const {
  Eigen::Matrix4d r = Eigen::Matrix4d::Identity();
  r.topLeftCorner<3, 3>() = cam[0].R_rect;
  return r * velo_to_cam();
}

Eigen::Matrix<double, 3, 4> KittiCalib::velo_to_image(int c) const {
  VKDBA_CHECK(c >= 0 && c < 4, "camera index ", c, " out of 0..3");
  return cam[static_cast<size_t>(c)].P_rect * velo_to_rect0();
}

Eigen::Matrix3d KittiCalib::K_rect(int c) const {
  VKDBA_CHECK(c >= 0 && c < 4, "camera index ", c, " out of 0..3");
  return cam[static_cast<size_t>(c)].P_rect.leftCols<3>();
}

Eigen::Vector3d KittiCalib::rect_offset(int c) const {
  Eigen::Matrix3d K = K_rect(c);
  return K.inverse() * cam[static_cast<size_t>(c)].P_rect.col(3);
}

int KittiCalib::width(int c) const { return static_cast<int>(cam.at(static_cast<size_t>(c)).S_rect[0]); }
int KittiCalib::height(int c) const { return static_cast<int>(cam.at(static_cast<size_t>(c)).S_rect[1]); }

KittiCalib parse_kitti_calib(std::string_view cam_to_cam, std::string_view velo_to_cam,
                             std::string_view imu_to_velo, const std::string& dir) {
  const std::string sep = dir.empty() || dir.back() == '/' ? "" : "/";
  KittiCalib k;
  {
    CalibText t = CalibText::parse(cam_to_cam, dir + sep + "calib_cam_to_cam.txt");
    if (t.has("calib_time")) k.cam_calib_time = t.value("calib_time");
    if (t.has("corner_dist")) k.corner_dist = t.number("corner_dist");
    for (int c = 0; c < 4; ++c) {
      KittiCamCalib& cc = k.cam[static_cast<size_t>(c)];
      // The rectified quantities are what every use needs: required.
      const std::string ks = cam_key("S_rect", c);
      checked_size(t, ks, 0);
      checked_size(t, ks, 1);
      cc.S_rect = t.vec2(ks);
      cc.R_rect = t.mat3(cam_key("R_rect", c));
      cc.P_rect = t.mat34(cam_key("P_rect", c));
      if (std::abs(cc.P_rect(0, 0)) < 1e-12 || std::abs(cc.P_rect(1, 1)) < 1e-12 || cc.P_rect(2, 2) == 0)
        fail(t.source(), ": key '", cam_key("P_rect", c), "' is not a projection matrix (zero focal length)");
      // The raw ones are optional, but all or none.
      if (t.has(cam_key("K", c))) {
        cc.S = t.vec2(cam_key("S", c));
        cc.K = t.mat3(cam_key("K", c));
        auto d = t.numbers(cam_key("D", c), 5);
        for (int i = 0; i < 5; ++i) cc.D[i] = d[static_cast<size_t>(i)];
        cc.R = t.mat3(cam_key("R", c));
        cc.T = t.vec3(cam_key("T", c));
        cc.has_raw = true;
      }
    }
  }
  {
    CalibText t = CalibText::parse(velo_to_cam, dir + sep + "calib_velo_to_cam.txt");
    if (t.has("calib_time")) k.velo_calib_time = t.value("calib_time");
    k.R_velo_to_cam = t.mat3("R");
    k.T_velo_to_cam = t.vec3("T");
    if (t.has("delta_f")) k.delta_f = t.vec2("delta_f");
    if (t.has("delta_c")) k.delta_c = t.vec2("delta_c");
  }
  if (!imu_to_velo.empty()) {
    CalibText t = CalibText::parse(imu_to_velo, dir + sep + "calib_imu_to_velo.txt");
    if (t.has("calib_time")) k.imu_calib_time = t.value("calib_time");
    k.R_imu_to_velo = t.mat3("R");
    k.T_imu_to_velo = t.vec3("T");
    k.has_imu = true;
  }
  return k;
}

KittiCalib read_kitti_calib(const std::string& date_dir) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(date_dir)) fail("calibration folder ", date_dir, " does not exist");
  const fs::path d(date_dir);
  const std::string imu_path = (d / "calib_imu_to_velo.txt").string();
  const std::string cam = read_text_file((d / "calib_cam_to_cam.txt").string());
  const std::string velo = read_text_file((d / "calib_velo_to_cam.txt").string());
  const std::string imu = fs::exists(imu_path) ? read_text_file(imu_path) : std::string();
  return parse_kitti_calib(cam, velo, imu, date_dir);
}

std::string format_cam_to_cam(const KittiCalib& k) {
  CalibText t;
  t.set("calib_time", k.cam_calib_time.empty() ? "09-Jan-2012 13:57:47" : k.cam_calib_time);
  t.set("corner_dist", fmt_e(k.corner_dist));
  for (int c = 0; c < 4; ++c) {
    const KittiCamCalib& cc = k.cam[static_cast<size_t>(c)];
    if (cc.has_raw) {
      t.set(cam_key("S", c), rowmajor(cc.S.transpose()));
      t.set(cam_key("K", c), rowmajor(cc.K));
      t.set(cam_key("D", c), rowmajor(cc.D.transpose()));
      t.set(cam_key("R", c), rowmajor(cc.R));
      t.set(cam_key("T", c), rowmajor(cc.T.transpose()));
    }
    t.set(cam_key("S_rect", c), rowmajor(cc.S_rect.transpose()));
    t.set(cam_key("R_rect", c), rowmajor(cc.R_rect));
    t.set(cam_key("P_rect", c), rowmajor(cc.P_rect));
  }
  return t.text();
}

std::string format_velo_to_cam(const KittiCalib& k) {
  CalibText t;
  t.set("calib_time", k.velo_calib_time.empty() ? "15-Mar-2012 11:37:16" : k.velo_calib_time);
  t.set("R", rowmajor(k.R_velo_to_cam));
  t.set("T", rowmajor(k.T_velo_to_cam.transpose()));
  t.set("delta_f", rowmajor(k.delta_f.transpose()));
  t.set("delta_c", rowmajor(k.delta_c.transpose()));
  return t.text();
}

std::string format_imu_to_velo(const KittiCalib& k) {
  CalibText t;
  t.set("calib_time", k.imu_calib_time.empty() ? "25-May-2012 16:47:16" : k.imu_calib_time);
  t.set("R", rowmajor(k.R_imu_to_velo));
  t.set("T", rowmajor(k.T_imu_to_velo.transpose()));
  return t.text();
}

void write_kitti_calib(const std::string& date_dir, const KittiCalib& k) {
  const std::filesystem::path d(date_dir);
  write_text_file((d / "calib_cam_to_cam.txt").string(), format_cam_to_cam(k));
  write_text_file((d / "calib_velo_to_cam.txt").string(), format_velo_to_cam(k));
  write_text_file((d / "calib_imu_to_velo.txt").string(), format_imu_to_velo(k));
}

}  // namespace vkdba::data
