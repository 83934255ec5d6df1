#include "host/data/odometry.h"

#include <cstdio>
#include <filesystem>

#include "host/common/error.h"
#include "host/data/calib_text.h"
#include "host/data/kitti_raw.h"
#include "host/data/text.h"

namespace vkdba::data {

namespace fs = std::filesystem;

std::vector<Eigen::Matrix4d> parse_odometry_poses(std::string_view text, const std::string& source) {
  std::vector<Eigen::Matrix4d> out;
  for (const Line& l : split_lines(text)) {
    auto t = split_ws(trim(l.text));
    if (t.empty()) continue;
    if (t.size() != 12) fail(source, ":", l.number, ": pose line has ", t.size(), " values, expected 12");
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    for (int i = 0; i < 12; ++i)
      if (!parse_double(t[static_cast<size_t>(i)], T(i / 4, i % 4)))
        fail(source, ":", l.number, ": pose value ", i + 1, " '", std::string(t[static_cast<size_t>(i)]),
             "' is not a finite number");
    out.push_back(T);
  }
  if (out.empty()) fail("pose file ", source, " has no poses");
  return out;
}

std::vector<Eigen::Matrix4d> read_odometry_poses(const std::string& path) {
  return parse_odometry_poses(read_text_file(path), path);
}

std::string format_odometry_poses(const std::vector<Eigen::Matrix4d>& poses) {
  std::string s;
  for (const auto& T : poses) {
    double v[12];
    for (int i = 0; i < 12; ++i) v[i] = T(i / 4, i % 4);
    s += fmt_e_list(v, 12) + "\n";
  }
  return s;
}

OdometryCalib parse_odometry_calib(std::string_view text, const std::string& source) {
  CalibText t = CalibText::parse(text, source);
  OdometryCalib c;
  for (int i = 0; i < 4; ++i) c.P[static_cast<size_t>(i)] = t.mat34("P" + std::to_string(i));
  const char* tr = t.has("Tr") ? "Tr" : t.has("Tr_velo_to_cam") ? "Tr_velo_to_cam" : nullptr;
  if (tr) {
    c.Tr.topRows<3>() = t.mat34(tr);
    c.has_Tr = true;
  }
  return c;
}

OdometryCalib read_odometry_calib(const std::string& path) {
  std::string p = fs::is_directory(path) ? (fs::path(path) / "calib.txt").string() : path;
  return parse_odometry_calib(read_text_file(p), p);
}

std::string format_odometry_calib(const OdometryCalib& c) {
  auto row = [](const Eigen::Matrix<double, 3, 4>& m) {
    std::string s;
    char buf[40];
    for (int i = 0; i < 12; ++i) {
      std::snprintf(buf, sizeof buf, "%s%.12e", i ? " " : "", m(i / 4, i % 4));
      s += buf;
    }
    return s;
  };
  std::string s;
  for (int i = 0; i < 4; ++i) s += "P" + std::to_string(i) + ": " + row(c.P[static_cast<size_t>(i)]) + "\n";
  if (c.has_Tr) s += "Tr: " + row(c.Tr.topRows<3>()) + "\n";
  return s;
}

std::vector<double> parse_odometry_times(std::string_view text, const std::string& source) {
  std::vector<double> out;
  for (const Line& l : split_lines(text)) {
    auto s = trim(l.text);
    if (s.empty()) continue;
    double v;
    if (!parse_double(s, v)) fail(source, ":", l.number, ": '", std::string(s), "' is not a time in seconds");
    out.push_back(v);
  }
  if (out.empty()) fail("times file ", source, " has no entries");
  return out;
}

std::vector<double> read_odometry_times(const std::string& path) {
  return parse_odometry_times(read_text_file(path), path);
}

std::vector<std::string> list_odometry_frames(const std::string& root, const std::string& seq, int cam) {
  const std::string dir = (fs::path(root) / "sequences" / seq / ("image_" + std::to_string(cam))).string();
  std::vector<std::string> out;
  for (const FrameFile& f : list_frame_files(dir)) out.push_back(f.path);
  if (out.empty()) fail("odometry sequence folder ", dir, " has no images");
  return out;
}

}  // namespace vkdba::data
