#include "host/data/kitti_raw.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

#include "host/common/error.h"
#include "host/data/image_io.h"
#include "host/data/text.h"

namespace vkdba::data {

namespace fs = std::filesystem;

std::string frame_name(int64_t index, int digits) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%0*lld", digits, static_cast<long long>(index));
  return buf;
}

std::vector<FrameFile> list_frame_files(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) fail("image folder ", dir, " does not exist");
  std::vector<FrameFile> out;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (!e.is_regular_file()) continue;
    const std::string name = e.path().filename().string();
    if (!has_image_extension(name)) continue;
    std::string stem = e.path().stem().string();
    bool digits = !stem.empty() && stem.size() <= 12;
    for (char c : stem) digits = digits && c >= '0' && c <= '9';
    int64_t idx;
    if (!digits || !parse_int64(stem, idx)) continue;
    out.push_back({idx, e.path().string()});
  }
  if (ec) fail("cannot list ", dir, ": ", ec.message());
  auto rank = [](const std::string& p) { return p.size() > 4 && p.compare(p.size() - 4, 4, ".png") == 0 ? 0 : 1; };
  std::sort(out.begin(), out.end(), [&](const FrameFile& a, const FrameFile& b) {
    if (a.index != b.index) return a.index < b.index;
    return rank(a.path) != rank(b.path) ? rank(a.path) < rank(b.path) : a.path < b.path;
  });
  // One file per index: a frame present as both .png and .jpg is read from the .png, as
  // kitti_image_path does.
  out.erase(std::unique(out.begin(), out.end(), [](const FrameFile& a, const FrameFile& b) { return a.index == b.index; }),
            out.end());
  return out;
}

std::string kitti_image_path(const std::string& drive_dir, int cam, int64_t frame) {
  const fs::path base = fs::path(drive_dir) / ("image_0" + std::to_string(cam)) / "data";
  const std::string stem = frame_name(frame);
  for (const char* ext : {".png", ".jpg", ".jpeg"}) {
    fs::path p = base / (stem + ext);
    if (fs::exists(p)) return p.string();
  }
  fail("frame ", frame, " of ", drive_dir, " camera ", cam, " not found (", (base / (stem + ".png")).string(),
       " or .jpg)");
}

std::vector<float> parse_velodyne(const void* data, size_t bytes, const std::string& source) {
  if (bytes % 16 != 0)
    fail("lidar scan ", source, " has ", bytes, " bytes, not a multiple of 16 (4 float32 per point)");
  std::vector<float> v(bytes / 4);
  if (bytes) std::memcpy(v.data(), data, bytes);
  return v;
}

std::vector<float> read_velodyne(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail("cannot open lidar scan ", path);
  in.seekg(0, std::ios::end);
  auto n = static_cast<std::streamoff>(in.tellg());
  in.seekg(0);
  if (n < 0) fail("cannot read lidar scan ", path);
  std::vector<char> buf(static_cast<size_t>(n));
  if (n && !in.read(buf.data(), n)) fail("error reading lidar scan ", path);
  return parse_velodyne(buf.data(), buf.size(), path);
}

void write_velodyne(const std::string& path, const std::vector<float>& xyzr) {
  VKDBA_CHECK(xyzr.size() % 4 == 0, "write_velodyne ", path, ": ", xyzr.size(), " floats, not a multiple of 4");
  write_binary_file(path, xyzr.data(), xyzr.size() * sizeof(float));
}

cv::Mat gt_depth_from_points(const KittiCalib& calib, const float* pts, size_t n, int cam) {
  VKDBA_CHECK(cam == 2 || cam == 3 || cam == 0 || cam == 1, "camera ", cam, " out of 0..3");
  const int W = calib.width(cam), H = calib.height(cam);
  const Eigen::Matrix<double, 3, 4> P = calib.velo_to_image(cam);
  cv::Mat depth(H, W, CV_32F, cv::Scalar(0));
  for (size_t i = 0; i < n; ++i) {
    const double x = pts[4 * i], y = pts[4 * i + 1], z = pts[4 * i + 2];
    if (!(x >= 0)) continue;  // also drops NaN
    const Eigen::Vector3d p = P * Eigen::Vector4d(x, y, z, 1.0);
    const double u = std::nearbyint(p[0] / p[2]) - 1, v = std::nearbyint(p[1] / p[2]) - 1;  // half to even
    if (!(u >= 0 && v >= 0 && u < W && v < H)) continue;
    float& d = depth.at<float>(static_cast<int>(v), static_cast<int>(u));
    const float fx = static_cast<float>(x);
    if (d == 0 || fx < d) d = fx;  // nearest wins
  }
  return depth;
}

cv::Mat gt_depth_from_velodyne(const std::string& date_dir, const std::string& drive_dir, int64_t frame, int cam) {
  KittiCalib calib = read_kitti_calib(date_dir);
  fs::path drive = fs::is_directory(drive_dir) ? fs::path(drive_dir) : fs::path(date_dir) / drive_dir;
  const std::string bin = (drive / "velodyne_points" / "data" / (frame_name(frame) + ".bin")).string();
  std::vector<float> pts = read_velodyne(bin);
  return gt_depth_from_points(calib, pts.data(), pts.size() / 4, cam);
}

Oxts parse_oxts(std::string_view text, const std::string& source) {
  auto lines = split_lines(text);
  std::string_view body;
  int number = 1;
  for (const Line& l : lines)
    if (!trim(l.text).empty()) {
      if (!body.empty()) fail(source, ":", l.number, ": OXTS file has more than one line of values");
      body = l.text;
      number = l.number;
    }
  auto t = split_ws(trim(body));
  if (t.size() != 30) fail(source, ":", number, ": OXTS line has ", t.size(), " values, expected 30");
  Oxts o;
  for (size_t i = 0; i < 30; ++i)
    if (!parse_double(t[i], o.v[i]))
      fail(source, ":", number, ": OXTS value ", i + 1, " '", std::string(t[i]), "' is not a number");
  return o;
}

Oxts read_oxts(const std::string& path) { return parse_oxts(read_text_file(path), path); }

std::string format_oxts(const Oxts& o) {
  std::string s;
  char buf[64];
  for (size_t i = 0; i < 30; ++i) {
    if (i >= 25) std::snprintf(buf, sizeof buf, "%d", static_cast<int>(o.v[i]));
    else if (i < 2) std::snprintf(buf, sizeof buf, "%.14f", o.v[i]);
    else std::snprintf(buf, sizeof buf, "%.17g", o.v[i]);
    if (i) s += ' ';
    s += buf;
  }
  return s + "\n";
}

std::vector<Eigen::Matrix4d> oxts_poses(const std::vector<Oxts>& packets) {
  std::vector<Eigen::Matrix4d> out;
  if (packets.empty()) return out;
  const double scale = std::cos(packets[0].lat() * M_PI / 180.0);
  for (const Oxts& o : packets) {
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T(0, 3) = scale * o.lon() * M_PI * kEarthRadius / 180.0;
    T(1, 3) = scale * kEarthRadius * std::log(std::tan((90.0 + o.lat()) * M_PI / 360.0));
    T(2, 3) = o.alt();
    Eigen::Matrix3d R = (Eigen::AngleAxisd(o.yaw(), Eigen::Vector3d::UnitZ()) *
                         Eigen::AngleAxisd(o.pitch(), Eigen::Vector3d::UnitY()) *
                         Eigen::AngleAxisd(o.roll(), Eigen::Vector3d::UnitX())).toRotationMatrix();
    T.topLeftCorner<3, 3>() = R;
    out.push_back(T);
  }
  return out;
}

namespace {
// Days since 1970-01-01 of a civil date (Howard Hinnant's algorithm).
int64_t days_from_civil(int64_t y, int64_t m, int64_t d) {
  y -= m <= 2;
  const int64_t era = (y >= 0 ? y : y - 399) / 400;
  const int64_t yoe = y - era * 400;
  const int64_t doy = (153 * (m + (m > 2 ? -3 : 9)) + 2) / 5 + d - 1;
  const int64_t doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
  return era * 146097 + doe - 719468;
}
}  // namespace

std::vector<double> parse_timestamps(std::string_view text, const std::string& source) {
  std::vector<double> out;
  double first = 0;
  for (const Line& l : split_lines(text)) {
    std::string_view s = trim(l.text);
    if (s.empty()) continue;
    int Y, M, D, h, m;
    double sec;
    char tail;
    std::string str(s);
    if (std::sscanf(str.c_str(), "%d-%d-%d %d:%d:%lf%c", &Y, &M, &D, &h, &m, &sec, &tail) != 6 || M < 1 ||
        M > 12 || D < 1 || D > 31 || h < 0 || h > 23 || m < 0 || m > 59 || !(sec >= 0 && sec < 61))
      fail(source, ":", l.number, ": expected a timestamp like '2011-09-26 13:02:25.964389445', found '", str, "'");
    double t = static_cast<double>(days_from_civil(Y, M, D)) * 86400.0 + h * 3600.0 + m * 60.0 + sec;
    if (out.empty()) first = t;
    out.push_back(t - first);
  }
  return out;
}

std::string format_timestamp(double t, const std::string& date) {
  // date "2011-09-26"; t in seconds of that day (< 86400).
  const int64_t ns_total = static_cast<int64_t>(std::llround(t * 1e9));
  const int64_t s = ns_total / 1000000000, ns = ns_total % 1000000000;
  char buf[64];
  std::snprintf(buf, sizeof buf, "%s %02lld:%02lld:%02lld.%09lld", date.c_str(), static_cast<long long>(s / 3600 % 24),
                static_cast<long long>(s / 60 % 60), static_cast<long long>(s % 60), static_cast<long long>(ns));
  return buf;
}

}  // namespace vkdba::data
