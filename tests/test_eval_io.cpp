// vkdba-test: cpu-only
// Colormap, depth writers and the inference plumbing (enumeration, batches, outputs).
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>

#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>

#include <cstring>
#include <set>

#include "host/common/error.h"
#include "host/data/image_io.h"
#include "host/eval/colormap.h"
#include "host/eval/depth_io.h"
#include "host/eval/infer_io.h"
#include "host/eval/report.h"
#include "tests/support/files.h"
#include "tests/support/testing.h"

using namespace vkdba::eval;
namespace fs = std::filesystem;
using vkdba::testing::FileSizeLimit;
using vkdba::testing::slurp;
using vkdba::testing::spit;
using vkdba::testing::TempDir;

namespace {


// Files (not folders) below dir, relative to it.
std::set<std::string> files_below(const fs::path& dir) {
  std::set<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) out.insert(e.path().lexically_relative(dir).generic_string());
  return out;
}

// Depth = 1 + 10 * the frame's mean red.
BatchDepthPredictor red_depth() {
  return batch_of([](const cv::Mat& f) { return cv::Mat(f.rows, f.cols, CV_32F, cv::Scalar(1.0 + 10.0 * cv::mean(f)[0])); });
}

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
  // Stems that collide keep their path below the inputs' common folder (a subfolder of the output).
  EXPECT_EQ(items[0].name, "a/0000000000");
  EXPECT_EQ(items[3].name, "b/0000000000");
  EXPECT_EQ(items[2].name, "0000000002");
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
  EXPECT_TRUE(fs::exists(dir / "out/a/0000000000_depth.npy"));
  EXPECT_TRUE(fs::exists(dir / "out/b/0000000001_disp.png"));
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

// Two inputs never write to one name: a.png and a.jpg side by side keep their extensions, a file
// given twice (or also inside a given folder) is processed once, an image named like a video's
// frame keeps its extension, and the counts are those of the files on disk.
TEST(EvalInferIo, NoTwoOutputsShareAName) {
  TempDir dir("infer_names");
  const fs::path in = dir.path / "inputs";
  fs::create_directories(in);
  vkdba::data::save_image((in / "a.png").string(), cv::Mat(8, 8, CV_8UC3, cv::Scalar(200, 0, 0)));
  vkdba::data::save_image((in / "a.jpg").string(), cv::Mat(8, 8, CV_8UC3, cv::Scalar(20, 0, 0)));
  InferOptions o;
  o.out_dir = dir / "out";
  o.progress = false;
  InferStats st = run_inference({in.string(), (in / "a.png").string(), (in / "." / "a.png").string()}, red_depth(), o);
  EXPECT_EQ(st.frames, 2);
  EXPECT_EQ(st.duplicates.size(), 2u);
  const std::set<std::string> written(st.written.begin(), st.written.end());
  EXPECT_EQ(written.size(), st.written.size()) << "one file was written twice";
  EXPECT_EQ(files_below(dir.path / "out"),
            (std::set<std::string>{"a.png_depth.png", "a.png_depth.npy", "a.png_disp.png", "a.jpg_depth.png",
                                   "a.jpg_depth.npy", "a.jpg_disp.png"}));
  // Each output is its own input's (red 200 vs 20, JPEG-rounded).
  EXPECT_NEAR(read_npy(dir / "out/a.png_depth.npy").at<float>(0, 0), 1.0 + 10.0 * 200 / 255, 1e-4);
  EXPECT_NEAR(read_npy(dir / "out/a.jpg_depth.npy").at<float>(0, 0), 1.0 + 10.0 * 20 / 255, 0.2);

  // A video "clip" (frames clip_000000...) next to an image "clip_000001.png".
  const fs::path mixed = dir.path / "mixed";
  fs::create_directories(mixed);
  {
    cv::VideoWriter w((mixed / "clip.avi").string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10, cv::Size(16, 16));
    ASSERT_TRUE(w.isOpened());
    for (int i = 0; i < 3; ++i) w.write(cv::Mat(16, 16, CV_8UC3, cv::Scalar(10, 60 * i, 200)));
  }
  vkdba::data::save_image((mixed / "clip_000001.png").string(), cv::Mat(8, 8, CV_8UC3, cv::Scalar(5, 5, 5)));
  o.out_dir = dir / "out_mixed";
  o.write_png16 = o.write_color = false;
  st = run_inference({mixed.string()}, red_depth(), o);
  EXPECT_EQ(st.frames, 4);
  EXPECT_EQ(files_below(dir.path / "out_mixed"),
            (std::set<std::string>{"clip.avi_000000_depth.npy", "clip.avi_000001_depth.npy",
                                   "clip.avi_000002_depth.npy", "clip_000001.png_depth.npy"}));
}

// A prediction holding a NaN (broken weights) stops inference naming the frame; nothing is
// written for it.
TEST(EvalInferIo, NonFinitePredictionIsRefused) {
  TempDir dir("infer_nan");
  vkdba::data::save_image(dir / "x.png", cv::Mat(6, 6, CV_8UC3, cv::Scalar(1, 2, 3)));
  InferOptions o;
  o.out_dir = dir / "out";
  o.progress = false;
  try {
    run_inference({dir / "x.png"}, batch_of([](const cv::Mat& f) {
                    cv::Mat d(f.rows, f.cols, CV_32F, cv::Scalar(5.0));
                    d.at<float>(2, 3) = NAN;
                    return d;
                  }), o);
    FAIL() << "a NaN depth map was written";
  } catch (const vkdba::Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("x"), std::string::npos) << m;
    EXPECT_NE(m.find("1 non-finite values of 36"), std::string::npos) << m;
  }
  EXPECT_TRUE(files_below(dir.path / "out").empty());
}

// A full disk (the file-size limit) is an Error naming the file for pictures, eval.json and
// the report; the previous file stays and no temporary file is left.
TEST(EvalWrites, FullDiskIsAnErrorNamingTheFile) {
  TempDir dir("writes_full");
  cv::Mat noise(64, 64, CV_8UC3);
  cv::randu(noise, 0, 255);
  write_image(dir / "p.png", noise);
  const auto size = fs::file_size(dir / "p.png");
  nlohmann::json ej = {{"depth", {{"abs_rel", 0.5}}}};
  write_eval_json(dir / "eval.json", ej);
  std::vector<std::string> errors;
  {
    FileSizeLimit full(100);
    auto expect_error = [&](const std::function<void()>& f) {
      try {
        f();
        errors.push_back("");
      } catch (const vkdba::Error& e) {
        errors.push_back(e.what());
      }
    };
    expect_error([&] { write_image(dir / "p.png", noise * 0.5); });
    expect_error([&] { write_eval_json(dir / "eval.json", {{"filler", std::string(500, 'x')}}); });
    ReportInputs ri;
    for (int i = 0; i < 50; ++i) ri.log.push_back({{"step", i}, {"loss", 1.0 / (i + 1)}});
    expect_error([&] { write_report(ri, dir / "report"); });
  }
  ASSERT_EQ(errors.size(), 3u);
  EXPECT_NE(errors[0].find(dir / "p.png"), std::string::npos) << errors[0];
  EXPECT_NE(errors[1].find(dir / "eval.json"), std::string::npos) << errors[1];
  EXPECT_NE(errors[2].find(dir / "report"), std::string::npos) << errors[2];
  for (const auto& m : errors) EXPECT_NE(m.find(std::strerror(EFBIG)), std::string::npos) << m;
  EXPECT_EQ(fs::file_size(dir / "p.png"), size);
  EXPECT_EQ(nlohmann::json::parse(std::ifstream(dir / "eval.json")), ej);
  for (const auto& f : files_below(dir.path)) EXPECT_NE(fs::path(f).extension(), ".tmp") << f;
}
