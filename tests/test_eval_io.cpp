// vkdba-test: cpu-only
// Colormap, depth writers and the inference plumbing (enumeration, batches, outputs).
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>

#include <unistd.h>

#include "host/common/error.h"
#include "host/data/image_io.h"
#include "host/eval/colormap.h"
#include "host/eval/depth_io.h"
#include "host/eval/infer_io.h"
#include "tests/support/testing.h"

using namespace vkdba::eval;
namespace fs = std::filesystem;
using vkdba::testing::TempDir;

namespace {

}  // namespace

TEST(EvalColormap, MonotoneInLightness) {
  // The continuous map: lightness strictly increasing, from near black to near white.
  double prev = -1;
  for (int i = 0; i <= 1000; ++i) {
    double L = srgb_lightness(magma_rgb(i / 1000.0));
    EXPECT_GT(L, prev) << "t = " << i / 1000.0;
    prev = L;
  }
  EXPECT_LT(srgb_lightness(magma_rgb(0)), 5);
  EXPECT_GT(srgb_lightness(magma_rgb(1)), 90);
  // The 8-bit table: non-decreasing up to rounding, and strictly increasing over 4 entries.
  const auto& lut = magma_lut_bgr();
  std::vector<double> L;
  for (const auto& c : lut) L.push_back(srgb_lightness(cv::Vec3d(c[2], c[1], c[0]) / 255.0));
  for (int i = 1; i < 256; ++i) EXPECT_GT(L[i], L[i - 1] - 0.3) << i;
  for (int i = 4; i < 256; ++i) EXPECT_GT(L[i], L[i - 4]) << i;
  // It is a colour map, not a grey ramp: the middle is saturated (red well above green).
  cv::Vec3d mid = magma_rgb(0.5);
  EXPECT_GT(mid[0] - mid[1], 0.3);
}

TEST(EvalColormap, ColorizeDisparity) {
  cv::Mat d(4, 25, CV_32F);
  for (int i = 0; i < 100; ++i) d.at<float>(i / 25, i % 25) = static_cast<float>(i);
  cv::Mat c = colorize_disparity(d);  // vmin = 0, vmax = 95th percentile = 94.05
  ASSERT_EQ(c.type(), CV_8UC3);
  ASSERT_EQ(c.size(), d.size());
  EXPECT_EQ(c.at<cv::Vec3b>(0, 0), magma_lut_bgr()[0]);
  EXPECT_EQ(c.at<cv::Vec3b>(3, 24), magma_lut_bgr()[255]);  // above vmax: clipped
  EXPECT_EQ(c.at<cv::Vec3b>(3, 20), magma_lut_bgr()[255]);  // 95 > 94.05
  EXPECT_NE(c.at<cv::Vec3b>(3, 18), magma_lut_bgr()[255]);  // 93 < 94.05
  // Depth shown as disparity: nearer is lighter.
  cv::Mat depth = (cv::Mat_<float>(1, 3) << 2.f, 10.f, 50.f);
  cv::Mat cd = colorize_depth(depth);
  auto light = [&](int x) {
    cv::Vec3b b = cd.at<cv::Vec3b>(0, x);
    return srgb_lightness(cv::Vec3d(b[2], b[1], b[0]) / 255.0);
  };
  EXPECT_GT(light(0), light(1));
  EXPECT_GT(light(1), light(2));
}

TEST(EvalDepthIo, Png16AndNpyRoundTrip) {
  TempDir dir("depthio");
  cv::Mat depth(5, 7, CV_32F);
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 7; ++x) depth.at<float>(y, x) = 0.37f * y + 11.13f * x + 0.01f;
  depth.at<float>(0, 0) = 0;       // no depth
  depth.at<float>(1, 1) = -4;      // invalid: written as 0
  write_depth_png16(dir / "d.png", depth);
  cv::Mat raw = cv::imread(dir / "d.png", cv::IMREAD_UNCHANGED);
  ASSERT_EQ(raw.type(), CV_16UC1);
  EXPECT_EQ(raw.at<uint16_t>(2, 3), static_cast<uint16_t>(std::lround(depth.at<float>(2, 3) * 256)));
  cv::Mat back = read_depth_png16(dir / "d.png");
  EXPECT_EQ(back.at<float>(0, 0), 0.f);
  EXPECT_EQ(back.at<float>(1, 1), 0.f);
  EXPECT_NEAR(back.at<float>(4, 6), depth.at<float>(4, 6), 0.5 / 256 + 1e-6);

  write_npy(dir / "d.npy", depth);
  // Header: magic, version 1.0, dict padded so the data starts at a multiple of 64.
  std::ifstream f(dir / "d.npy", std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(f)), {});
  ASSERT_GE(bytes.size(), 10u);
  EXPECT_EQ(bytes.substr(1, 5), "NUMPY");
  size_t hlen = static_cast<unsigned char>(bytes[8]) | (static_cast<unsigned char>(bytes[9]) << 8);
  EXPECT_EQ((10 + hlen) % 64, 0u);
  EXPECT_NE(bytes.find("'shape': (5, 7)"), std::string::npos);
  EXPECT_EQ(bytes.size(), 10 + hlen + 5 * 7 * 4);
  cv::Mat n = read_npy(dir / "d.npy");
  ASSERT_EQ(n.size(), depth.size());
  EXPECT_EQ(cv::norm(n, depth, cv::NORM_INF), 0.0);  // exact floats

  write_disparity_png(dir / "c.png", depth);
  cv::Mat c = cv::imread(dir / "c.png");
  EXPECT_EQ(c.size(), depth.size());
  EXPECT_THROW(read_npy(dir / "c.png"), vkdba::Error);
}

TEST(EvalInferIo, FoldersVideosBatchesAndOutputs) {
  TempDir dir("infer");
  fs::create_directories(dir.path / "a");
  fs::create_directories(dir.path / "b");
  // Two folders holding the same file names, so names must be made unique.
  for (int i = 0; i < 3; ++i) {
    cv::Mat rgb(12, 20, CV_8UC3, cv::Scalar(40 * i, 80, 120));
    char name[32];
    std::snprintf(name, sizeof name, "%010d.png", i);
    vkdba::data::save_image((dir.path / "a" / name).string(), rgb);
    if (i < 2) vkdba::data::save_image((dir.path / "b" / name).string(), rgb);
  }
  std::ofstream(dir / "a/notes.txt") << "not an image";
  // A 4-frame MJPEG video.
  std::string video = dir / "clip.avi";
  {
    cv::VideoWriter w(video, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10, cv::Size(32, 16));
    ASSERT_TRUE(w.isOpened());
    for (int i = 0; i < 4; ++i) w.write(cv::Mat(16, 32, CV_8UC3, cv::Scalar(10, 60 * i, 200)));
  }
  auto items = enumerate_inputs({dir / "a", dir / "b", video});
  ASSERT_EQ(items.size(), 6u);
  EXPECT_EQ(items[0].name, "a_0000000000");
  EXPECT_EQ(items[3].name, "b_0000000000");
  EXPECT_EQ(items[5].kind, InputItem::Kind::kVideo);
  EXPECT_EQ(items[5].name, "clip");
  EXPECT_THROW(enumerate_inputs({dir / "missing.png"}), vkdba::Error);
  EXPECT_THROW(enumerate_inputs({dir / "a/notes.txt"}), vkdba::Error);

  // Predictor: depth = 1 + 10 * mean red of the frame, at half size; counts batch sizes.
  std::vector<size_t> batches;
  BatchDepthPredictor pred = [&](const std::vector<cv::Mat>& frames) {
    batches.push_back(frames.size());
    std::vector<cv::Mat> out;
    for (const auto& f : frames) {
      EXPECT_EQ(f.type(), CV_32FC3);
      double red = cv::mean(f)[0];
      out.emplace_back(f.rows / 2, f.cols / 2, CV_32F, cv::Scalar(1.0 + 10.0 * red));
    }
    return out;
  };
  InferOptions o;
  o.out_dir = dir / "out";
  o.batch_size = 4;
  o.progress = false;
  InferStats st = run_inference({dir / "a", dir / "b", video}, pred, o);
  EXPECT_EQ(st.frames, 9);
  EXPECT_EQ(batches, (std::vector<size_t>{4, 4, 1}));
  EXPECT_EQ(st.written.size(), 27u);
  // a/0000000002.png has a unique name (no prefix); save_image takes RGB, so red is 80.
  cv::Mat d = read_npy(dir / "out/0000000002_depth.npy");
  EXPECT_EQ(d.size(), cv::Size(10, 6));
  EXPECT_NEAR(d.at<float>(0, 0), 1.0 + 10.0 * 80 / 255.0, 1e-4);
  cv::Mat p = read_depth_png16(dir / "out/0000000002_depth.png");
  EXPECT_NEAR(p.at<float>(3, 3), d.at<float>(3, 3), 1.0 / 256);
  EXPECT_TRUE(fs::exists(dir / "out/clip_000003_disp.png"));
  cv::Mat v = read_npy(dir / "out/clip_000000_depth.npy");
  EXPECT_EQ(v.size(), cv::Size(16, 8));

  // A frame limit, a single-frame predictor wrapped into batches, only the npy writer.
  InferOptions o2 = o;
  o2.out_dir = dir / "out2";
  o2.max_frames = 2;
  o2.write_png16 = o2.write_color = false;
  st = run_inference({dir / "a"}, batch_of([](const cv::Mat& f) {
                       return cv::Mat(f.rows, f.cols, CV_32F, cv::Scalar(3.0));
                     }), o2);
  EXPECT_EQ(st.frames, 2);
  EXPECT_EQ(st.written.size(), 2u);
  EXPECT_FALSE(fs::exists(dir / "out2/0000000002_depth.npy"));
  // A predictor returning the wrong count is an error.
  EXPECT_THROW(run_inference({dir / "a"}, [](const std::vector<cv::Mat>&) {
                 return std::vector<cv::Mat>{};
               }, o2),
               vkdba::Error);
}
