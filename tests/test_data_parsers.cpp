// vkdba-test: cpu-only
// Parsers of the dataset formats (calibration, splits, odometry, OXTS, timestamps, Cityscapes
// camera files) and the errors on bad input: each names the file, and the key or line.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <string>

#include "host/common/error.h"
#include "host/data/calib_text.h"
#include "host/data/cityscapes.h"
#include "host/data/gen/dataset.h"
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

// Runs f and returns the vkdba::Error message (fails the test if none is thrown).
template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const vkdba::Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "no vkdba::Error thrown";
  return "";
}

#define EXPECT_HAS(msg, part) EXPECT_NE(std::string(msg).find(part), std::string::npos) << "message: " << (msg)

fs::path temp_root() { return fs::temp_directory_path() / ("vkdba_test_parsers_" + std::to_string(getpid())); }

fs::path temp_dir(const std::string& name) {
  fs::path d = temp_root() / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

// Removes this process's temporary folder when the tests end.
struct TempCleanup : ::testing::Environment {
  void TearDown() override { fs::remove_all(temp_root()); }
};
const auto* const kCleanup = ::testing::AddGlobalTestEnvironment(new TempCleanup);

// A real KITTI 2011_09_26 calib_cam_to_cam.txt excerpt style: the same keys and formatting.
std::string cam_to_cam_text() { return format_cam_to_cam(make_kitti_calib(375, 1242)); }

}  // namespace

TEST(DataParsers, CalibTextKeepsValuesAndLines) {
  const std::string t = "calib_time: 09-Jan-2012 13:57:47\nS_rect_02: 1.242000e+03 3.750000e+02\n"
                        "P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 "
                        "1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03\n";
  CalibText c = CalibText::parse(t, "x/calib_cam_to_cam.txt");
  EXPECT_EQ(c.value("calib_time"), "09-Jan-2012 13:57:47");
  auto P = c.mat34("P_rect_02");
  EXPECT_EQ(P(0, 0), 7.215377e+02);
  EXPECT_EQ(P(1, 3), 2.163791e-01);
  EXPECT_EQ(P(2, 3), 2.745884e-03);
  EXPECT_EQ(c.vec2("S_rect_02")[0], 1242.0);
  // Writing gives the text back.
  EXPECT_EQ(c.text(), t);
}

TEST(DataParsers, CalibrationSurvivesToTheLastDigit) {
  const KittiCalib k = make_kitti_calib(64, 192);
  const KittiCalib r = parse_kitti_calib(format_cam_to_cam(k), format_velo_to_cam(k), format_imu_to_velo(k), "d");
  for (int c = 0; c < 4; ++c) {
    EXPECT_EQ(r.cam[c].P_rect, k.cam[c].P_rect) << c;
    EXPECT_EQ(r.cam[c].R_rect, k.cam[c].R_rect) << c;
    EXPECT_EQ(r.cam[c].S_rect, k.cam[c].S_rect) << c;
    EXPECT_EQ(r.cam[c].K, k.cam[c].K) << c;
    EXPECT_EQ(r.cam[c].D, k.cam[c].D) << c;
  }
  EXPECT_EQ(r.R_velo_to_cam, k.R_velo_to_cam);
  EXPECT_EQ(r.T_velo_to_cam, k.T_velo_to_cam);
  EXPECT_EQ(r.R_imu_to_velo, k.R_imu_to_velo);
  EXPECT_EQ(r.T_imu_to_velo, k.T_imu_to_velo);
  EXPECT_EQ(format_cam_to_cam(r), format_cam_to_cam(k));
  // KITTI's printed values are what the generator uses at KITTI's size.
  const KittiCalib full = make_kitti_calib(375, 1242);
  EXPECT_EQ(full.cam[2].P_rect(0, 0), 7.215377e+02);
  EXPECT_EQ(full.cam[2].P_rect(0, 2), 6.095593e+02);
  EXPECT_EQ(full.cam[2].P_rect(1, 2), 1.728540e+02);
  EXPECT_EQ(full.cam[2].P_rect(0, 3), 4.485728e+01);
  EXPECT_EQ(full.width(2), 1242);
  EXPECT_EQ(full.height(2), 375);
}

TEST(DataParsers, CalibrationWithoutAKeyNamesFileAndKey) {
  std::string t = cam_to_cam_text();
  const size_t a = t.find("P_rect_02:");
  t.erase(a, t.find('\n', a) - a + 1);
  const std::string velo = format_velo_to_cam(make_kitti_calib(375, 1242));
  std::string msg = error_of([&] { parse_kitti_calib(t, velo, "", "/data/2011_09_26"); });
  EXPECT_HAS(msg, "/data/2011_09_26/calib_cam_to_cam.txt");
  EXPECT_HAS(msg, "P_rect_02");
  EXPECT_HAS(msg, "missing");
  // velo_to_cam without T.
  std::string v2 = velo.substr(0, velo.find("T: "));
  msg = error_of([&] { parse_kitti_calib(cam_to_cam_text(), v2, "", "/data/d"); });
  EXPECT_HAS(msg, "calib_velo_to_cam.txt");
  EXPECT_HAS(msg, "'T'");
}

TEST(DataParsers, MalformedCalibrationNamesLine) {
  std::string msg = error_of([] { CalibText::parse("a: 1\nno colon here\n", "f.txt"); });
  EXPECT_HAS(msg, "f.txt:2");
  msg = error_of([] { CalibText::parse("R: 1 2 3\nR: 4\n", "f.txt"); });
  EXPECT_HAS(msg, "f.txt:2");
  EXPECT_HAS(msg, "'R'");
  CalibText c = CalibText::parse("x: 1\nR: 1 2 3 4 5 6 7 8\nT: 1 2 abc\n", "f.txt");
  msg = error_of([&] { c.mat3("R"); });
  EXPECT_HAS(msg, "f.txt:2");
  EXPECT_HAS(msg, "8 values, expected 9");
  msg = error_of([&] { c.vec3("T"); });
  EXPECT_HAS(msg, "f.txt:3");
  EXPECT_HAS(msg, "'abc'");
  msg = error_of([&] { CalibText::parse("S_rect_02: nan 1\n", "f").vec2("S_rect_02"); });
  EXPECT_HAS(msg, "not a finite number");
}

TEST(DataParsers, MissingCalibrationFile) {
  fs::path d = temp_dir("nocalib");
  std::string msg = error_of([&] { read_kitti_calib(d.string()); });
  EXPECT_HAS(msg, (d / "calib_cam_to_cam.txt").string());
  msg = error_of([&] { read_kitti_calib((d / "absent").string()); });
  EXPECT_HAS(msg, "absent");
  // imu_to_velo is optional.
  write_text_file((d / "calib_cam_to_cam.txt").string(), cam_to_cam_text());
  write_text_file((d / "calib_velo_to_cam.txt").string(), format_velo_to_cam(make_kitti_calib(375, 1242)));
  KittiCalib k = read_kitti_calib(d.string());
  EXPECT_FALSE(k.has_imu);
  EXPECT_EQ(k.width(2), 1242);
}

TEST(DataParsers, SplitLines) {
  auto e = parse_split("2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n"
                       "2011_09_26/2011_09_26_drive_0022_sync 473 r\r\n\n",
                       "s.txt");
  ASSERT_EQ(e.size(), 2u);
  EXPECT_EQ(e[0].folder, "2011_09_26/2011_09_26_drive_0002_sync");
  EXPECT_EQ(e[0].frame, 69);
  EXPECT_EQ(e[0].side, 'l');
  EXPECT_EQ(e[0].cam(), 2);
  EXPECT_EQ(e[1].frame, 473);
  EXPECT_EQ(e[1].cam(), 3);
  EXPECT_EQ(e[0].id(), "2011_09_26/2011_09_26_drive_0002_sync 0000000069 l");
  EXPECT_EQ(parse_split(format_split(e), "again"), e);
}

TEST(DataParsers, BadSplitLinesNameFileAndLine) {
  std::string msg = error_of([] { parse_split("a 1 l\nb 2\n", "list.txt"); });
  EXPECT_HAS(msg, "list.txt:2");
  msg = error_of([] { parse_split("a -1 l\n", "list.txt"); });
  EXPECT_HAS(msg, "list.txt:1");
  msg = error_of([] { parse_split("a 1 x\n", "list.txt"); });
  EXPECT_HAS(msg, "side 'x'");
}

TEST(DataParsers, EmptySplitListIsAnError) {
  std::string msg = error_of([] { parse_split("", "empty.txt"); });
  EXPECT_HAS(msg, "empty.txt");
  EXPECT_HAS(msg, "no entries");
  fs::path d = temp_dir("split");
  write_text_file((d / "test_files.txt").string(), "\n\n");
  msg = error_of([&] { read_split((d / "test_files.txt").string()); });
  EXPECT_HAS(msg, (d / "test_files.txt").string());
  msg = error_of([&] { read_split((d / "missing.txt").string()); });
  EXPECT_HAS(msg, "missing.txt");
}

TEST(DataParsers, OdometryPosesAndCalib) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T(0, 3) = 1.5;
  T(2, 3) = -2.25;
  T(0, 1) = 0.125;
  auto poses = parse_odometry_poses(format_odometry_poses({Eigen::Matrix4d::Identity(), T}), "p");
  ASSERT_EQ(poses.size(), 2u);
  EXPECT_EQ(poses[1], T);
  std::string msg = error_of([] { parse_odometry_poses("1 0 0 0 0 1 0 0 0 0 1\n", "poses/09.txt"); });
  EXPECT_HAS(msg, "poses/09.txt:1");
  EXPECT_HAS(msg, "11 values");
  msg = error_of([] { parse_odometry_poses("", "poses/09.txt"); });
  EXPECT_HAS(msg, "poses/09.txt");

  OdometryCalib c;
  const KittiCalib k = make_kitti_calib(64, 192);
  for (int i = 0; i < 4; ++i) c.P[i] = k.cam[i].P_rect;
  c.Tr = k.velo_to_rect0();
  c.has_Tr = true;
  OdometryCalib r = parse_odometry_calib(format_odometry_calib(c), "calib.txt");
  for (int i = 0; i < 4; ++i) EXPECT_EQ(r.P[i], c.P[i]);
  EXPECT_LT((r.Tr - c.Tr).cwiseAbs().maxCoeff(), 1e-12);
  msg = error_of([] { parse_odometry_calib("P0: 1 0 0 0 0 1 0 0 0 0 1 0\n", "seq/calib.txt"); });
  EXPECT_HAS(msg, "seq/calib.txt");
  EXPECT_HAS(msg, "'P1'");
  auto times = parse_odometry_times("0.000000e+00\n1.037359e-01\n", "times.txt");
  EXPECT_EQ(times[1], 1.037359e-01);
  msg = error_of([] { parse_odometry_times("0.0\nabc\n", "times.txt"); });
  EXPECT_HAS(msg, "times.txt:2");
}

TEST(DataParsers, OxtsAndTimestamps) {
  Oxts o;
  for (int i = 0; i < 30; ++i) o.v[i] = i < 25 ? 0.1 * (i + 1) : 4;
  o.v[0] = 49.011212804408;
  o.v[1] = 8.4237240600584;
  Oxts r = parse_oxts(format_oxts(o), "oxts.txt");
  for (int i = 0; i < 30; ++i) EXPECT_DOUBLE_EQ(r.v[i], o.v[i]) << i;
  std::string msg = error_of([] { parse_oxts("1 2 3\n", "oxts/data/0000000000.txt"); });
  EXPECT_HAS(msg, "oxts/data/0000000000.txt:1");
  EXPECT_HAS(msg, "3 values, expected 30");
  auto t = parse_timestamps("2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26.074398247\n", "ts");
  ASSERT_EQ(t.size(), 2u);
  EXPECT_NEAR(t[1], 0.110008802, 1e-6);
  EXPECT_EQ(format_timestamp(13 * 3600 + 2 * 60 + 25.964389445), "2011-09-26 13:02:25.964389445");
  msg = error_of([] { parse_timestamps("2011-09-26 13:02\n", "image_02/timestamps.txt"); });
  EXPECT_HAS(msg, "image_02/timestamps.txt:1");
}

TEST(DataParsers, CityscapesCamera) {
  const char* j = R"({"extrinsic": {"baseline": 0.209313, "pitch": 0.038, "roll": 0.0, "x": 1.7, "y": 0.1,
                      "yaw": -0.0195, "z": 1.18}, "intrinsic": {"fx": 2262.52, "fy": 2265.3017905988554,
                      "u0": 1096.98, "v0": 513.137}})";
  CityscapesCamera c = parse_cityscapes_camera(j, "aachen_000000_000019_camera.json");
  EXPECT_EQ(c.fx, 2262.52);
  EXPECT_EQ(c.v0, 513.137);
  EXPECT_EQ(c.pitch, 0.038);
  EXPECT_EQ(c.K()(0, 2), 1096.98);
  EXPECT_EQ(parse_cityscapes_camera(format_cityscapes_camera(c), "again").fy, c.fy);
  std::string msg = error_of([] { parse_cityscapes_camera(R"({"intrinsic": {"fx": 1, "fy": 1, "u0": 1}})", "cam.json"); });
  EXPECT_HAS(msg, "cam.json");
  EXPECT_HAS(msg, "intrinsic.v0");
  msg = error_of([] { parse_cityscapes_camera("{not json", "cam.json"); });
  EXPECT_HAS(msg, "cam.json");
  EXPECT_EQ(cityscapes_kept_rows(1024), 768);
  EXPECT_EQ(crop_hood(cv::Mat(100, 8, CV_8UC3)).rows, 75);
}

TEST(DataBadInput, MissingImage) {
  fs::path d = temp_dir("img");
  std::string msg = error_of([&] { load_image((d / "0000000000.png").string()); });
  EXPECT_HAS(msg, (d / "0000000000.png").string());
  msg = error_of([&] { kitti_image_path(d.string(), 2, 7); });
  EXPECT_HAS(msg, "0000000007.png");
}

TEST(DataBadInput, TruncatedPngAndJpeg) {
  fs::path d = temp_dir("trunc");
  cv::Mat img(40, 60, CV_8UC3);
  cv::randu(img, 0, 255);
  for (const char* ext : {".png", ".jpg"}) {
    const std::string good = (d / (std::string("good") + ext)).string();
    save_image(good, img);
    cv::Mat back = load_image(good);
    EXPECT_EQ(back.type(), CV_32FC3);
    EXPECT_EQ(back.size(), img.size());
    std::string bytes = read_text_file(good);
    const std::string cut = (d / (std::string("cut") + ext)).string();
    write_text_file(cut, bytes.substr(0, bytes.size() * 2 / 3));
    std::string msg = error_of([&] { load_image(cut); });
    EXPECT_HAS(msg, cut);
    EXPECT_HAS(msg, "truncated");
  }
  // Not an image at all.
  write_text_file((d / "text.png").string(), "hello");
  EXPECT_HAS(error_of([&] { load_image((d / "text.png").string()); }), "text.png");
  // Empty file.
  write_text_file((d / "empty.png").string(), "");
  EXPECT_HAS(error_of([&] { load_image((d / "empty.png").string()); }), "empty");
}

TEST(DataBadInput, LoadImageConvertsToRgbFloat) {
  fs::path d = temp_dir("rgb");
  cv::Mat img(2, 3, CV_8UC3, cv::Scalar(10, 20, 30));  // stored as R=10, G=20, B=30
  save_image((d / "a.png").string(), img);
  cv::Mat f = load_image((d / "a.png").string());
  EXPECT_FLOAT_EQ(f.at<cv::Vec3f>(1, 2)[0], 10.0f / 255);
  EXPECT_FLOAT_EQ(f.at<cv::Vec3f>(1, 2)[2], 30.0f / 255);
  EXPECT_EQ(image_size((d / "a.png").string()), cv::Size(3, 2));
}

TEST(DataBadInput, WrongVelodyneSize) {
  fs::path d = temp_dir("velo");
  const std::string p = (d / "0000000000.bin").string();
  std::vector<float> pts = {1, 2, 3, 0.5f, 4, 5, 6, 0.25f};
  write_velodyne(p, pts);
  EXPECT_EQ(read_velodyne(p), pts);
  write_text_file(p, std::string(30, 'x'));
  std::string msg = error_of([&] { read_velodyne(p); });
  EXPECT_HAS(msg, p);
  EXPECT_HAS(msg, "30 bytes");
  EXPECT_HAS(error_of([&] { read_velodyne((d / "none.bin").string()); }), "none.bin");
}

TEST(DataBadInput, DepthPngRoundTrip) {
  fs::path d = temp_dir("depth");
  cv::Mat m(3, 4, CV_32F, cv::Scalar(0));
  m.at<float>(0, 0) = 12.5f;
  m.at<float>(1, 2) = 255.99f;
  m.at<float>(2, 3) = 300.0f;  // too far for 16 bits: no value
  save_depth_png((d / "d.png").string(), m);
  cv::Mat r = load_depth_png((d / "d.png").string());
  EXPECT_FLOAT_EQ(r.at<float>(0, 0), 12.5f);
  EXPECT_NEAR(r.at<float>(1, 2), 255.99f, 0.5 / kDepthPngScale);
  EXPECT_EQ(r.at<float>(2, 3), 0.0f);
  EXPECT_EQ(r.at<float>(1, 1), 0.0f);
  cv::Mat rgb(3, 4, CV_8UC3, cv::Scalar(1, 2, 3));
  save_image((d / "rgb.png").string(), rgb);
  EXPECT_HAS(error_of([&] { load_depth_png((d / "rgb.png").string()); }), "rgb.png");
}

TEST(DataGtDepth, EvaluationConvention) {
  // An axis-swap rig: lidar x forward = camera z, so (x, y, z) lands at (f (-y) / x + cx, f (-z) / x + cy).
  KittiCalib k = make_kitti_calib(375, 1242);
  k.R_velo_to_cam << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  k.T_velo_to_cam.setZero();
  k.cam[0].R_rect.setIdentity();
  Eigen::Matrix<double, 3, 4> P = Eigen::Matrix<double, 3, 4>::Zero();
  P(0, 0) = P(1, 1) = 128;  // powers of two keep every product exact
  P(0, 2) = 50.5;
  P(1, 2) = 20;
  P(2, 2) = 1;
  k.cam[2].P_rect = P;
  k.cam[2].S_rect = Eigen::Vector2d(80, 40);
  auto pt = [](double u, double v, double x) {  // lidar point projecting to (u, v) at depth x
    return std::vector<float>{static_cast<float>(x), static_cast<float>(-(u - 50.5) * x / 128),
                              static_cast<float>(-(v - 20) * x / 128), 0.5f};
  };
  std::vector<float> pts;
  auto add = [&](std::vector<float> p) { pts.insert(pts.end(), p.begin(), p.end()); };
  add(pt(50.5, 20, 8));       // u = 50.5 rounds to 50 (half to even) -> column 49; v = 20 -> row 19
  add(pt(51.5, 20, 16));      // u = 51.5 rounds to 52 -> column 51
  add(pt(30, 10, 32));        // column 29, row 9 ...
  add(pt(30.25, 10.25, 16));  // ... the same pixel, nearer: wins
  add(pt(0.25, 10, 8));       // rounds to 0 -> column -1: dropped
  add(pt(80.75, 10, 8));      // rounds to 81 -> column 80 = W: dropped
  add({-5, 0, 0, 1});         // behind the lidar: dropped
  cv::Mat d = gt_depth_from_points(k, pts.data(), pts.size() / 4, 2);
  ASSERT_EQ(d.rows, 40);
  ASSERT_EQ(d.cols, 80);
  EXPECT_FLOAT_EQ(d.at<float>(19, 49), 8.0f);
  EXPECT_FLOAT_EQ(d.at<float>(19, 51), 16.0f);
  EXPECT_FLOAT_EQ(d.at<float>(9, 29), 16.0f);
  int nonzero = cv::countNonZero(d);
  EXPECT_EQ(nonzero, 3);
}
