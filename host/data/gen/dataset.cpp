#include "host/data/gen/dataset.h"

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <sstream>

#include "host/common/error.h"
#include "host/common/progress.h"
#include "host/data/cityscapes.h"
#include "host/data/gen/render.h"
#include "host/data/image_io.h"
#include "host/data/kitti_raw.h"
#include "host/data/odometry.h"
#include "host/data/parallel.h"
#include "host/data/rng.h"
#include "host/data/split.h"
#include "host/data/text.h"

namespace vkdba::data {

namespace fs = std::filesystem;
using gen::Scene;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kLat0 = 49.011212804408, kLon0 = 8.4237240600584, kAlt0 = 112.98;  // Karlsruhe
constexpr double kDayStart = 13 * 3600 + 2 * 60 + 25.964389445;                     // 13:02:25.96

Eigen::Matrix3d mat3(std::initializer_list<double> v) {
  Eigen::Matrix3d m;
  auto it = v.begin();
  for (int i = 0; i < 9; ++i) m(i / 3, i % 3) = *it++;
  return m;
}

std::string path_str(const fs::path& p) { return p.string(); }

// One unit of work: a frame of a KITTI raw drive, of an odometry sequence or of a Cityscapes
// sequence.
enum class Kind { Raw, Odometry, Cityscapes };
struct Job {
  Kind kind;
  int seq;    // index into the sequence list
  int frame;
};

struct Sequence {
  Kind kind;
  std::string dir;      // drive folder / sequence folder / city folder
  std::string name;     // odometry "09" / drive folder name / Cityscapes sequence number
  int number = 0;
  std::unique_ptr<Scene> scene;
  gen::CameraView cs_view0;  // Cityscapes: camera in the vehicle frame (as a view at identity)
  CityscapesCamera cs_cam;
  double day_start = kDayStart;
};

}  // namespace

KittiCalib make_kitti_calib(int height, int width) {
  VKDBA_CHECK(height >= 8 && width >= 8, "image size ", width, "x", height, " is too small (8x8 at least)");
  KittiCalib k;
  k.cam_calib_time = "09-Jan-2012 13:57:47";
  k.corner_dist = 9.95e-02;
  const Eigen::Matrix3d K0 = mat3({7.215377e+02, 0, 6.095593e+02, 0, 7.215377e+02, 1.728540e+02, 0, 0, 1});
  const Eigen::Vector3d p4[4] = {{0, 0, 0},
                                 {-3.875744e+02, 0, 0},
                                 {4.485728e+01, 2.163791e-01, 2.745884e-03},
                                 {-3.395242e+02, 2.199936e+00, 2.729905e-03}};
  const double sx = width / 1242.0, sy = height / 375.0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = K(1, 1) = K0(0, 0) * sx;
  K(0, 2) = sx * (K0(0, 2) + 0.5) - 0.5;
  K(1, 2) = sy * (K0(1, 2) + 0.5) - 0.5;
  const Eigen::Matrix3d R_rect[4] = {
      mat3({9.999239e-01, 9.837760e-03, -7.445048e-03, -9.869795e-03, 9.999421e-01, -4.278459e-03, 7.402527e-03,
            4.351614e-03, 9.999631e-01}),
      mat3({9.996878e-01, -8.976826e-03, 2.331651e-02, 8.876121e-03, 9.999508e-01, 4.418952e-03, -2.335503e-02,
            -4.210612e-03, 9.997184e-01}),
      mat3({9.998817e-01, 1.511453e-02, -2.841595e-03, -1.511724e-02, 9.998853e-01, -9.338510e-04, 2.827154e-03,
            9.766976e-04, 9.999955e-01}),
      mat3({9.998321e-01, -7.193136e-03, 1.685599e-02, 7.232804e-03, 9.999712e-01, -2.293585e-03, -1.683901e-02,
            2.415116e-03, 9.998553e-01})};
  for (int c = 0; c < 4; ++c) {
    KittiCamCalib& cc = k.cam[static_cast<size_t>(c)];
    const Eigen::Vector3d t = K0.inverse() * p4[c];  // metric offset of camera c in rectified cam 0
    cc.S_rect = Eigen::Vector2d(width, height);
    cc.R_rect = R_rect[c];
    cc.P_rect.leftCols<3>() = K;
    cc.P_rect.col(3) = K * t;
    // The raw (unrectified) side, for completeness: KITTI's raw sensor scaled alike.
    cc.has_raw = true;
    cc.S = Eigen::Vector2d(std::round(1392.0 * sx), std::round(512.0 * sy));
    cc.K = K;
    cc.K(0, 0) *= 1.02;
    cc.K(1, 1) *= 1.02;
    cc.D << -3.728755e-01, 2.037299e-01, 2.219027e-03, 1.383707e-03, -7.233722e-02;
    cc.R = R_rect[c].transpose();
    cc.T = Eigen::Vector3d(t.x(), 0, 0);
  }
  k.velo_calib_time = "15-Mar-2012 11:37:16";
  k.R_velo_to_cam = mat3({7.533745e-03, -9.999714e-01, -6.166020e-04, 1.480249e-02, 7.280733e-04, -9.998902e-01,
                          9.998621e-01, 7.523790e-03, 1.480755e-02});
  k.T_velo_to_cam = Eigen::Vector3d(-4.069766e-03, -7.631618e-02, -2.717806e-01);
  k.delta_f = Eigen::Vector2d(0, 0);
  k.delta_c = Eigen::Vector2d(0, 0);
  k.imu_calib_time = "25-May-2012 16:47:16";
  k.R_imu_to_velo = mat3({9.999976e-01, 7.553071e-04, -2.035826e-03, -7.854027e-04, 9.998898e-01, -1.482298e-02,
                          2.024406e-03, 1.482454e-02, 9.998881e-01});
  k.T_imu_to_velo = Eigen::Vector3d(-8.086759e-01, 3.195559e-01, -7.997231e-01);
  k.has_imu = true;
  // Round every value to the printed digits: what the files say is what the renderer uses.
  return parse_kitti_calib(format_cam_to_cam(k), format_velo_to_cam(k), format_imu_to_velo(k), "generated");
}

std::string drive_folder(const std::string& date, int number) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%s_drive_%04d_sync", date.c_str(), number);
  return date + "/" + buf;
}

std::string generation_marker(const GenerateConfig& c) {
  std::string s = "vkdba generated dataset v1\n";
  auto kv = [&](const std::string& k, const std::string& v) { s += k + " " + v + "\n"; };
  kv("seed", std::to_string(c.seed));
  kv("size", std::to_string(c.height) + "x" + std::to_string(c.width));
  kv("drives", std::to_string(c.drives) + "x" + std::to_string(c.frames));
  kv("test_drives", std::to_string(c.test_drives) + "x" + std::to_string(c.test_frames) + " list " +
                        std::to_string(c.test_list_per_drive));
  kv("val_fraction", fmt_exact(c.val_fraction));
  std::string seqs;
  for (const auto& q : c.odometry_sequences) seqs += q + ",";
  kv("odometry", seqs + " x" + std::to_string(c.odometry_frames));
  kv("cityscapes", std::to_string(c.cityscapes_sequences));
  kv("date", c.date);
  kv("lidar", std::string(c.write_lidar ? "on" : "off") + " fov " + fmt_exact(c.lidar_fov_deg) + " step " +
                  fmt_exact(c.lidar_azimuth_step_deg) + " noise " + fmt_exact(c.lidar_noise_m));
  kv("supersample", std::to_string(c.scene.supersample));
  kv("texture_dir", c.scene.texture_dir.empty() ? "-" : c.scene.texture_dir);
  kv("world", c.scene.varied ? "varied" : "classic");
  return s;
}

GeneratedDataset dataset_paths(const GenerateConfig& cfg) {
  GeneratedDataset d;
  d.root = cfg.out;
  const fs::path root(cfg.out);
  d.train_split = path_str(root / "splits" / "train_files.txt");
  d.val_split = path_str(root / "splits" / "val_files.txt");
  d.test_split = path_str(root / "splits" / "test_files.txt");
  d.odometry_root = path_str(root / "odometry");
  d.odometry_sequences = cfg.odometry_sequences;
  if (cfg.cityscapes_sequences > 0) d.cityscapes_root = path_str(root / "cityscapes");
  // Test drives are 0002, 0004, ...; training drives take the remaining numbers in order.
  std::vector<int> test, train;
  for (int i = 0; i < cfg.test_drives; ++i) test.push_back(2 * (i + 1));
  for (int n = 1; static_cast<int>(train.size()) < cfg.drives; ++n)
    if (std::find(test.begin(), test.end(), n) == test.end()) train.push_back(n);
  for (int n : train) d.train_drives.push_back(drive_folder(cfg.date, n));
  for (int n : test) d.test_drives.push_back(drive_folder(cfg.date, n));
  return d;
}

namespace {

uint64_t raw_seed(const GenerateConfig& cfg, int number) {
  return hash_key(cfg.seed, 0xd417eull, static_cast<uint64_t>(number));
}

// Varied world: the i-th drive of each split (training, test) is street class i mod 3, so every
// split holds alleys, streets and boulevards in turn rather than whatever the draws give.
gen::SceneParams raw_params(const GenerateConfig& cfg, int number) {
  gen::SceneParams p = cfg.scene;
  if (!p.varied || p.street_class >= 0) return p;
  const GeneratedDataset d = dataset_paths(cfg);
  const std::string folder = drive_folder(cfg.date, number);
  for (const auto* list : {&d.train_drives, &d.test_drives}) {
    const auto it = std::find(list->begin(), list->end(), folder);
    if (it != list->end()) p.street_class = static_cast<int>(it - list->begin()) % 3;
  }
  return p;
}

uint64_t odometry_seed(const GenerateConfig& cfg, const std::string& name) {
  uint64_t h = 0;
  for (char ch : name) h = h * 131 + static_cast<unsigned char>(ch);
  return hash_key(cfg.seed, 0x0d0ull, h);
}

gen::LidarParams lidar_params(const GenerateConfig& cfg, const KittiCalib& calib) {
  gen::LidarParams lp;
  lp.fov_deg = cfg.lidar_fov_deg;
  lp.noise_m = cfg.lidar_noise_m;
  const double pix = std::atan(1.0 / calib.K_rect(2)(0, 0)) * 180 / kPi;
  lp.azimuth_step_deg = cfg.lidar_azimuth_step_deg > 0 ? cfg.lidar_azimuth_step_deg : std::max(0.18, pix);
  return lp;
}

Oxts make_oxts(const Scene& S, int i) {
  const auto& fr = S.frames;
  const Eigen::Matrix4d& T = fr[static_cast<size_t>(i)].T_world_imu;
  const Eigen::Matrix4d& T0 = fr[0].T_world_imu;
  const double scale = std::cos(kLat0 * kPi / 180);
  const double mx0 = scale * kLon0 * kPi * kEarthRadius / 180;
  const double my0 = scale * kEarthRadius * std::log(std::tan((90 + kLat0) * kPi / 360));
  const double mx = mx0 + T(0, 3) - T0(0, 3), my = my0 + T(1, 3) - T0(1, 3);
  Oxts o;
  o.v[0] = 360.0 / kPi * std::atan(std::exp(my / (scale * kEarthRadius))) - 90.0;
  o.v[1] = mx * 180.0 / (kPi * kEarthRadius * scale);
  if (i == 0) {
    o.v[0] = kLat0;
    o.v[1] = kLon0;
  }
  o.v[2] = kAlt0 + T(2, 3);
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  o.v[5] = std::atan2(R(1, 0), R(0, 0));                      // yaw
  o.v[4] = -std::asin(std::clamp(R(2, 0), -1.0, 1.0));        // pitch
  o.v[3] = std::atan2(R(2, 1), R(2, 2));                      // roll
  const double v = fr[static_cast<size_t>(i)].speed;
  o.v[6] = v * std::sin(o.v[5]);  // vn
  o.v[7] = v * std::cos(o.v[5]);  // ve
  o.v[8] = v;                     // vf
  const int j = i > 0 ? i - 1 : std::min(1, static_cast<int>(fr.size()) - 1);
  const double dt = fr[static_cast<size_t>(i)].t - fr[static_cast<size_t>(j)].t;
  const double a = dt != 0 ? (fr[static_cast<size_t>(i)].speed - fr[static_cast<size_t>(j)].speed) / dt : 0;
  const Eigen::Matrix3d Rj = fr[static_cast<size_t>(j)].T_world_imu.topLeftCorner<3, 3>();
  const double wz = dt != 0 ? std::remainder(o.v[5] - std::atan2(Rj(1, 0), Rj(0, 0)), 2 * kPi) / dt : 0;
  o.v[11] = o.v[14] = a;          // ax, af
  o.v[13] = o.v[16] = 9.81;       // az, au (gravity, as the unit reports it)
  o.v[19] = o.v[22] = wz;         // wz, wu
  o.v[23] = 0.02;                 // pos_accuracy
  o.v[24] = 0.02;                 // vel_accuracy
  o.v[25] = 4;                    // navstat
  o.v[26] = 10;                   // numsats
  o.v[27] = o.v[28] = o.v[29] = 4;  // posmode velmode orimode
  return o;
}

// The Cityscapes camera on the vehicle: 1.7 m ahead of the IMU, 1.22 m above the ground,
// pitched down by 0.038 rad.
gen::CameraView cityscapes_view(const CityscapesCamera& cam, const Eigen::Matrix4d& T_world_imu, int W, int H) {
  const Eigen::Matrix3d R0 = (Eigen::Matrix3d() << 0, 0, 1, -1, 0, 0, 0, -1, 0).finished();
  const Eigen::Matrix3d R_vc = Eigen::AngleAxisd(cam.pitch, Eigen::Vector3d::UnitY()).toRotationMatrix() * R0;
  gen::CameraView v;
  v.R_wc = T_world_imu.topLeftCorner<3, 3>() * R_vc;
  v.C = (T_world_imu * Eigen::Vector4d(cam.x, cam.y, cam.z - 0.93, 1)).head<3>();
  v.fx = cam.fx;
  v.fy = cam.fy;
  v.cx = cam.u0;
  v.cy = cam.v0;
  v.width = W;
  v.height = H;
  return v;
}

// The ego car's hood in the bottom of a Cityscapes frame (the part the readers crop away).
void paint_hood(cv::Mat& rgb) {
  const int H = rgb.rows, W = rgb.cols;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const double u = (x - 0.5 * W) / (0.5 * W);
      const double top = H * (0.80 + 0.06 * u * u);
      if (y < top) continue;
      const double g = 40 + 30 * (1 - (y - top) / std::max(1.0, H - top)) * (1 - 0.5 * std::abs(u));
      rgb.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uchar>(g), static_cast<uchar>(g), static_cast<uchar>(g + 5));
    }
}

void write_drive_meta(const Sequence& q, const GenerateConfig& cfg, const KittiCalib& calib) {
  const Scene& S = *q.scene;
  const fs::path d(q.dir);
  const std::string date = cfg.date.substr(0, 4) + "-" + cfg.date.substr(5, 2) + "-" + cfg.date.substr(8, 2);
  std::string ts, ts0, ts1;
  for (const auto& f : S.frames) {
    ts += format_timestamp(q.day_start + f.t, date) + "\n";
    ts0 += format_timestamp(q.day_start + f.t - 0.0515, date) + "\n";
    ts1 += format_timestamp(q.day_start + f.t + 0.0515, date) + "\n";
  }
  write_text_file(path_str(d / "image_02" / "timestamps.txt"), ts);
  write_text_file(path_str(d / "image_03" / "timestamps.txt"), ts);
  write_text_file(path_str(d / "oxts" / "timestamps.txt"), ts);
  if (cfg.write_lidar) {
    write_text_file(path_str(d / "velodyne_points" / "timestamps.txt"), ts);
    write_text_file(path_str(d / "velodyne_points" / "timestamps_start.txt"), ts0);
    write_text_file(path_str(d / "velodyne_points" / "timestamps_end.txt"), ts1);
  }
  write_text_file(path_str(d / "oxts" / "dataformat.txt"),
                  "lat lon alt roll pitch yaw vn ve vf vl vu ax ay az af al au wx wy wz wf wl wu pos_accuracy "
                  "vel_accuracy navstat numsats posmode velmode orimode\n");
  // Exact ground truth: rectified camera 0 poses relative to the first frame, and the motion.
  std::vector<Eigen::Matrix4d> poses;
  const Eigen::Matrix4d T0inv = gen::world_from_rect0(calib, S.frames[0].T_world_imu).inverse();
  std::string ptxt, ftxt = "# frame time_s speed_mps moved s_m\n";
  for (size_t i = 0; i < S.frames.size(); ++i) {
    const auto& f = S.frames[i];
    const Eigen::Matrix4d T = T0inv * gen::world_from_rect0(calib, f.T_world_imu);
    for (int k = 0; k < 12; ++k) ptxt += (k ? " " : "") + fmt_exact(T(k / 4, k % 4));
    ptxt += "\n";
    char buf[160];
    std::snprintf(buf, sizeof buf, "%zu %.9f %.6f %d %.6f\n", i, f.t, f.speed, f.moved ? 1 : 0, f.s);
    ftxt += buf;
  }
  write_text_file(path_str(d / "exact" / "poses_cam0.txt"), ptxt);
  write_text_file(path_str(d / "exact" / "frames.txt"), ftxt);
}

// An odometry sequence's times, calibration, poses and exact poses.
void write_odometry_meta(const Sequence& q, const fs::path& root, const KittiCalib& calib) {
  const Scene& S = *q.scene;
  std::string times;
  for (const auto& f : S.frames) times += fmt_e(f.t) + "\n";
  write_text_file(path_str(fs::path(q.dir) / "times.txt"), times);
  OdometryCalib oc;
  for (int c = 0; c < 4; ++c) oc.P[static_cast<size_t>(c)] = calib.cam[static_cast<size_t>(c)].P_rect;
  oc.Tr = calib.velo_to_rect0();
  oc.has_Tr = true;
  write_text_file(path_str(fs::path(q.dir) / "calib.txt"), format_odometry_calib(oc));
  std::vector<Eigen::Matrix4d> poses;
  const Eigen::Matrix4d T0inv = gen::world_from_rect0(calib, S.frames[0].T_world_imu).inverse();
  for (const auto& f : S.frames) poses.push_back(T0inv * gen::world_from_rect0(calib, f.T_world_imu));
  write_text_file(path_str(root / "odometry" / "poses" / (q.name + ".txt")), format_odometry_poses(poses));
  std::string exact;
  for (const auto& T : poses) {
    for (int k = 0; k < 12; ++k) exact += (k ? " " : "") + fmt_exact(T(k / 4, k % 4));
    exact += "\n";
  }
  write_text_file(path_str(root / "odometry" / "exact" / (q.name + ".txt")), exact);
}

// The split lists: the test drives' evenly spaced frames, the others' frames (both cameras)
// into train and val by a hash of the frame.
void write_splits(const std::vector<Sequence>& seqs, const GeneratedDataset& out, const GenerateConfig& cfg) {
  std::vector<SplitEntry> train, val, test;
  for (const Sequence& q : seqs) {
    if (q.kind != Kind::Raw) continue;
    const int n = static_cast<int>(q.scene->frames.size());
    const bool is_test = std::find(out.test_drives.begin(), out.test_drives.end(), q.name) != out.test_drives.end();
    if (is_test) {
      const int m = std::min(cfg.test_list_per_drive, n);
      for (int k = 0; k < m; ++k) {
        const int f = m == 1 ? n / 2 : 2 + static_cast<int>(std::lround(k * (n - 5.0) / (m - 1)));
        test.push_back({q.name, std::clamp(f, 0, n - 1), 'l'});
      }
    } else {
      for (int f = 1; f + 1 < n; ++f) {
        const bool is_val = unit_from_bits(hash_key(cfg.seed, 0x7a1ull, static_cast<uint64_t>(q.number), static_cast<uint64_t>(f))) <
                            cfg.val_fraction;
        for (char side : {'l', 'r'}) (is_val ? val : train).push_back({q.name, f, side});
      }
    }
  }
  if (!train.empty()) write_split(out.train_split, train);
  if (!val.empty()) write_split(out.val_split, val);
  if (!test.empty()) write_split(out.test_split, test);
}

// Cityscapes-style sequence i: 30 frames at 17 fps through a Cityscapes camera at cs_w x cs_h.
Sequence cityscapes_sequence(const GenerateConfig& cfg, const GeneratedDataset& out, int i, int cs_w, int cs_h,
                             const std::vector<gen::PhotoTexture>& photos) {
  Sequence q;
  q.kind = Kind::Cityscapes;
  q.number = i;
  q.name = "gencity";
  q.dir = out.cityscapes_root;
  gen::SceneParams sp = cfg.scene;
  sp.fps = 17;
  q.scene = std::make_unique<Scene>(gen::make_scene(sp, hash_key(cfg.seed, 0xc17ull, static_cast<uint64_t>(i)), 30, &photos));
  CityscapesCamera cam;
  cam.fx = cam.fy = 2262.52 * cs_w / 2048.0;
  cam.u0 = (1096.98 + 0.5) * cs_w / 2048.0 - 0.5;
  cam.v0 = (513.137 + 0.5) * cs_h / 1024.0 - 0.5;
  cam.baseline = 0.209313;
  cam.pitch = 0.038;
  cam.x = 1.7;
  cam.y = 0.1;
  cam.z = 1.22;
  // What the json stores (rounded by its printing) is what is rendered.
  q.cs_cam = parse_cityscapes_camera(format_cityscapes_camera(cam), "generated");
  return q;
}

}  // namespace

GeneratedDataset generate_dataset(const GenerateConfig& cfg) {
  VKDBA_CHECK(!cfg.out.empty(), "generate: no output folder");
  VKDBA_CHECK(cfg.drives >= 0 && cfg.test_drives >= 0 && cfg.cityscapes_sequences >= 0, "generate: negative counts");
  VKDBA_CHECK(cfg.frames >= 1 && cfg.test_frames >= 1 && cfg.odometry_frames >= 1, "generate: frame counts must be >= 1");
  VKDBA_CHECK(cfg.date.size() == 10 && cfg.date[4] == '_' && cfg.date[7] == '_', "generate: date '", cfg.date,
              "' is not like 2011_09_26");
  const fs::path root(cfg.out);
  const fs::path marker = root / kMarkerFile;
  std::error_code ec;
  if (fs::exists(root) && !fs::is_empty(root, ec) && !fs::exists(marker) && !cfg.force)
    fail("generate: ", cfg.out, " is not empty and was not made by the generator (no ", kMarkerFile,
         "); choose an empty folder or pass --force");
  // A previous generation is replaced whole, so no stale frames survive.
  if (fs::exists(marker)) {
    fs::remove(marker);
    for (const char* sub : {"splits", "odometry", "cityscapes"}) fs::remove_all(root / sub);
    fs::remove_all(root / cfg.date);
  }
  make_dirs(cfg.out);

  GeneratedDataset out = dataset_paths(cfg);
  const KittiCalib calib = make_kitti_calib(cfg.height, cfg.width);
  const gen::LidarParams lp = lidar_params(cfg, calib);
  const std::vector<gen::PhotoTexture> photos = gen::load_photo_textures(cfg.scene.texture_dir);
  write_kitti_calib(path_str(root / cfg.date), calib);

  // Sequences and their scenes.
  std::vector<Sequence> seqs;
  auto add_raw = [&](const std::string& folder, int frames) {
    Sequence q;
    q.kind = Kind::Raw;
    q.dir = path_str(root / folder);
    q.name = folder;
    q.number = std::stoi(folder.substr(folder.size() - 9, 4));
    q.day_start = kDayStart + 600.0 * q.number;
    q.scene = std::make_unique<Scene>(gen::make_scene(raw_params(cfg, q.number), raw_seed(cfg, q.number), frames, &photos));
    seqs.push_back(std::move(q));
  };
  std::vector<std::string> all_drives = out.train_drives;
  all_drives.insert(all_drives.end(), out.test_drives.begin(), out.test_drives.end());
  std::sort(all_drives.begin(), all_drives.end());
  for (const auto& d : all_drives) {
    const bool is_test = std::find(out.test_drives.begin(), out.test_drives.end(), d) != out.test_drives.end();
    add_raw(d, is_test ? cfg.test_frames : cfg.frames);
  }
  for (const auto& name : cfg.odometry_sequences) {
    VKDBA_CHECK(!name.empty() && name.find('/') == std::string::npos, "generate: bad odometry sequence name '", name, "'");
    Sequence q;
    q.kind = Kind::Odometry;
    q.name = name;
    q.dir = path_str(root / "odometry" / "sequences" / name);
    q.scene = std::make_unique<Scene>(gen::make_scene(cfg.scene, odometry_seed(cfg, name), cfg.odometry_frames, &photos));
    seqs.push_back(std::move(q));
  }
  const int cs_w = cfg.width, cs_h = std::max(8, cfg.width / 2);
  for (int i = 0; i < cfg.cityscapes_sequences; ++i) seqs.push_back(cityscapes_sequence(cfg, out, i, cs_w, cs_h, photos));

  std::vector<Job> jobs;
  for (size_t s = 0; s < seqs.size(); ++s)
    for (int f = 0; f < static_cast<int>(seqs[s].scene->frames.size()); ++f) jobs.push_back({seqs[s].kind, static_cast<int>(s), f});

  auto run_job = [&](int64_t ji) {
    const Job& j = jobs[static_cast<size_t>(ji)];
    const Sequence& q = seqs[static_cast<size_t>(j.seq)];
    const Scene& S = *q.scene;
    const Eigen::Matrix4d& T = S.frames[static_cast<size_t>(j.frame)].T_world_imu;
    const uint64_t key = hash_key(cfg.seed, static_cast<uint64_t>(j.seq), static_cast<uint64_t>(j.frame));
    if (j.kind == Kind::Raw) {
      const fs::path d(q.dir);
      const std::string name = frame_name(j.frame);
      for (int cam : {2, 3}) {
        gen::RenderOutput r = gen::render_view(S, j.frame, gen::kitti_camera(calib, T, cam), hash_key(key, static_cast<uint64_t>(cam)));
        const std::string c = "0" + std::to_string(cam);
        save_image(path_str(d / ("image_" + c) / "data" / (name + ".png")), r.rgb);
        save_depth_png(path_str(d / "exact" / ("depth_" + c) / (name + ".png")), r.depth);
      }
      if (cfg.write_lidar)
        write_velodyne(path_str(d / "velodyne_points" / "data" / (name + ".bin")),
                       gen::lidar_scan(S, j.frame, gen::world_from_velo(calib, T), lp, hash_key(key, 99)));
      write_text_file(path_str(d / "oxts" / "data" / (name + ".txt")), format_oxts(make_oxts(S, j.frame)));
    } else if (j.kind == Kind::Odometry) {
      gen::RenderOutput r = gen::render_view(S, j.frame, gen::kitti_camera(calib, T, 2), hash_key(key, 2));
      save_image(path_str(fs::path(q.dir) / "image_2" / (frame_name(j.frame, 6) + ".png")), r.rgb);
    } else {
      gen::RenderOutput r = gen::render_view(S, j.frame, cityscapes_view(q.cs_cam, T, cs_w, cs_h), key);
      paint_hood(r.rgb);
      const std::string split = "train";
      save_image(cityscapes_image_path(q.dir, split, q.name, q.number, j.frame), r.rgb);
      write_text_file(cityscapes_camera_path(q.dir, split, q.name, q.number, j.frame), format_cityscapes_camera(q.cs_cam));
    }
  };
  const int threads = cfg.threads > 0 ? cfg.threads : hardware_threads();
  std::unique_ptr<Progress> bar;
  if (cfg.progress) bar = std::make_unique<Progress>("generate " + cfg.out, static_cast<int64_t>(jobs.size()));
  parallel_for(static_cast<int64_t>(jobs.size()), threads, run_job, [&](int64_t done) {
    if (bar) bar->update(done);
  });
  if (bar) bar->finish();

  // Per-sequence files.
  for (const Sequence& q : seqs) {
    if (q.kind == Kind::Raw) write_drive_meta(q, cfg, calib);
    if (q.kind == Kind::Odometry) write_odometry_meta(q, root, calib);
  }

  write_splits(seqs, out, cfg);
  write_text_file(path_str(marker), generation_marker(cfg));
  return out;
}

GenerateConfig default_dataset_config(const std::string& root, uint64_t seed, int height, int width) {
  GenerateConfig c;
  c.out = root;
  c.seed = seed;
  c.height = height;
  c.width = width;
  // Many short drives rather than a few long ones: each drive is a street of its own. Depth
  // trained on exact depth generalises with the number of streets (0.246 on 16 streets of 13
  // frames, 0.186 on 128 of 7, the same steps; docs/results.md, "The supervised ceiling"), and a
  // network trained on 2 streets learnt those 2 ("Training streets").
  c.drives = 128;
  c.frames = 7;
  // 100 test frames on 10 streets of their own (each drive has its own scene seed): 10 of each
  // drive's 14 frames are listed, so the test drives cost less than twice the old single drive.
  c.test_drives = 10;
  c.test_frames = 14;
  c.test_list_per_drive = 10;
  c.odometry_sequences = {"09"};
  c.odometry_frames = 60;
  c.cityscapes_sequences = 1;
  c.lidar_fov_deg = 120;
  return c;
}

GeneratedDataset generate_default_dataset(const std::string& root, uint64_t seed, int height, int width) {
  return generate_or_reuse(default_dataset_config(root, seed, height, width));
}

GeneratedDataset generate_or_reuse(const GenerateConfig& c) {
  const std::string& root = c.out;
  const fs::path marker = fs::path(root) / kMarkerFile;
  if (fs::exists(marker)) {
    std::string have;
    try {
      have = read_text_file(marker.string());
    } catch (const Error&) {
    }
    const std::string want = generation_marker(c);
    if (have == want) {
      GeneratedDataset d = dataset_paths(c);
      d.cached = true;
      return d;
    }
    // Replacing it pulls the frames from under any run still reading them: say so, and what differs.
    auto lines = [](const std::string& t) {
      std::vector<std::string> v;
      std::istringstream is(t);
      for (std::string l; std::getline(is, l);) v.push_back(l);
      return v;
    };
    const auto old_lines = lines(have), new_lines = lines(want);
    std::string was, now;
    for (size_t i = 0; i < std::max(old_lines.size(), new_lines.size()); ++i) {
      const std::string a = i < old_lines.size() ? old_lines[i] : "", b = i < new_lines.size() ? new_lines[i] : "";
      if (a == b) continue;
      const char* sep = was.empty() ? "" : ", ";
      was += sep + a;
      now += sep + b;
    }
    std::fprintf(stderr,
                 "vkdba: %s holds a generated dataset of another configuration (%s); replacing it with %s "
                 "(use another --data folder to keep both)\n",
                 root.c_str(), was.c_str(), now.c_str());
  }
  return generate_dataset(c);
}

gen::Scene raw_drive_scene(const GenerateConfig& cfg, int drive_number, int frames) {
  const auto photos = gen::load_photo_textures(cfg.scene.texture_dir);
  return gen::make_scene(raw_params(cfg, drive_number), raw_seed(cfg, drive_number), frames, &photos);
}

gen::Scene odometry_scene(const GenerateConfig& cfg, const std::string& name) {
  const auto photos = gen::load_photo_textures(cfg.scene.texture_dir);
  return gen::make_scene(cfg.scene, odometry_seed(cfg, name), cfg.odometry_frames, &photos);
}

}  // namespace vkdba::data
