// vkdba-test: cpu-only
// Plots and the run report: files are produced, the pages carry the numbers, the pictures
// show what was drawn.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <unistd.h>

#include "host/common/error.h"
#include "host/eval/depth_io.h"
#include "host/eval/plot.h"
#include "host/eval/report.h"
#include "tests/support/testing.h"

using namespace vkdba::eval;
namespace fs = std::filesystem;
using vkdba::testing::TempDir;

namespace {

std::string slurp(const std::string& p) {
  std::ifstream f(p);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

PoseList circle_drive(int n, double scale) {
  PoseList p;
  for (int i = 0; i < n; ++i) {
    Pose m = Pose::Identity();
    m(0, 3) = scale * 20 * (1 - std::cos(i * 0.05));
    m(2, 3) = scale * 20 * std::sin(i * 0.05);
    p.push_back(m);
  }
  return p;
}

}  // namespace

TEST(EvalPlot, NiceTicks) {
  EXPECT_EQ(nice_ticks(0, 10, 5), (std::vector<double>{0, 2, 4, 6, 8, 10}));
  auto t = nice_ticks(0.013, 0.087, 4);  // step 0.02
  ASSERT_EQ(t.size(), 4u);
  EXPECT_NEAR(t[0], 0.02, 1e-12);
  EXPECT_NEAR(t[3], 0.08, 1e-12);
  t = nice_ticks(-3, 1190, 6);  // raw step 198.8 -> 200; 0 exactly, nothing past the range
  EXPECT_EQ(t, (std::vector<double>{0, 200, 400, 600, 800, 1000}));
  t = nice_ticks(-3, 1200, 6);  // raw step 200.5 -> 500
  EXPECT_EQ(t, (std::vector<double>{0, 500, 1000}));
  EXPECT_EQ(tick_label(0.25, 0.05), "0.25");
  EXPECT_EQ(tick_label(3000, 1000), "3000");
}

TEST(EvalPlot, LinesAreDrawnWhereTheDataIs) {
  // A rising line in blue (the first palette colour): the top right of the axes holds blue
  // pixels, the top left does not.
  Series s{"loss", {0, 1, 2, 3, 4}, {0, 1, 2, 3, 4}};
  PlotOptions o;
  o.title = "t";
  o.xlabel = "step";
  o.ylabel = "loss";
  cv::Mat img = plot_lines({s}, o);
  ASSERT_EQ(img.size(), cv::Size(o.width, o.height));
  auto blue_in = [&](cv::Rect r) {
    int n = 0;
    for (int y = r.y; y < r.y + r.height; ++y)
      for (int x = r.x; x < r.x + r.width; ++x) {
        cv::Vec3b c = img.at<cv::Vec3b>(y, x);
        n += c[0] > 150 && c[2] < 80;
      }
    return n;
  };
  int w = o.width, h = o.height;
  EXPECT_GT(blue_in(cv::Rect(w - 200, 50, 150, 60)), 10);
  EXPECT_EQ(blue_in(cv::Rect(90, 140, 150, 60)), 0);
  EXPECT_GT(blue_in(cv::Rect(90, h - 150, 150, 80)), 10);
  EXPECT_THROW(plot_lines({Series{"bad", {1, 2}, {1}}}, o), vkdba::Error);
}

TEST(EvalReport, RunFolderToPages) {
  TempDir dir("report");
  // A JSON-lines log with loss terms and a learning rate.
  {
    std::ofstream f(dir.path / "log.jsonl");
    for (int s = 0; s < 200; ++s)
      f << nlohmann::json{{"step", s * 10}, {"loss", 1.0 / (1 + 0.05 * s)}, {"photo_loss", 0.5 / (1 + 0.04 * s)},
                          {"lr", 1e-4}, {"note", "text is ignored"}}.dump()
        << "\n";
  }
  // An evaluation file in the eval_json layout.
  DepthEvalOptions opts;
  opts.garg_crop = false;
  cv::Mat gt(20, 30, CV_32F, cv::Scalar(8.f)), pred(20, 30, CV_32F, cv::Scalar(4.f));
  DepthEvalResult depth = evaluate_depth({gt}, {pred}, opts);
  OdometryEvalResult od;
  od.sequence = "09";
  od.ate.ate = {0.0123, 0.0141};
  od.ate.mean = 0.0132;
  od.ate.std = 0.0009;
  std::ofstream(dir.path / "eval.json") << eval_json(&depth, {od}).dump(2);

  ReportInputs in;
  in.title = "test run";
  in.log_path = (dir.path / "log.jsonl").string();
  in.eval_path = (dir.path / "eval.json").string();
  // Frames from memory and from files (a 16-bit depth PNG and an .npy).
  cv::Mat rgb(40, 120, CV_32FC3, cv::Scalar(0.2, 0.5, 0.8));
  cv::Mat sparse = cv::Mat::zeros(40, 120, CV_32F);
  for (int x = 0; x < 120; x += 7) sparse.at<float>(30, x) = 10.f + x * 0.1f;
  cv::Mat dense(40, 120, CV_32F);
  for (int y = 0; y < 40; ++y)
    for (int x = 0; x < 120; ++x) dense.at<float>(y, x) = 5.f + y;
  write_depth_png16((dir.path / "gt.png").string(), sparse);
  write_npy((dir.path / "pred.npy").string(), dense);
  ReportFrame a{"frame_a", rgb, sparse, dense, "", "", ""};
  ReportFrame b{"frame_b", rgb, {}, {}, "", (dir.path / "gt.png").string(), (dir.path / "pred.npy").string()};
  in.frames = {a, b};
  in.gt_trajectory = circle_drive(60, 1.0);
  in.pred_trajectory = circle_drive(60, 0.25);

  fs::path out = dir.path / "report";
  ReportOutputs r = write_report(in, out.string());
  ASSERT_TRUE(fs::exists(r.markdown));
  ASSERT_TRUE(fs::exists(r.html));
  for (const char* p : {"loss.png", "frames.png", "trajectory.png", "curves.png"})
    EXPECT_TRUE(fs::exists(out / p)) << p;
  EXPECT_FALSE(fs::exists(out / "curve_0.png"));  // the other curves share one grid
  EXPECT_EQ(r.pictures.size(), 4u);

  std::string md = slurp(r.markdown), html = slurp(r.html);
  EXPECT_NE(md.find("# test run"), std::string::npos);
  EXPECT_NE(md.find("![loss curves](loss.png)"), std::string::npos);
  EXPECT_NE(md.find("| abs_rel |"), std::string::npos) << md;
  // Median scaling makes the constant prediction exact: abs_rel 0.000.
  EXPECT_NE(md.find("| 0.000 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| 09 | 0.0132 | 0.0009 | 2 |"), std::string::npos) << md;
  EXPECT_NE(md.find("scaled by 4"), std::string::npos) << md;  // 0.25-scale prediction
  EXPECT_NE(md.find("| photo_loss |"), std::string::npos);
  EXPECT_EQ(md.find("note"), std::string::npos);  // non-numeric keys are not plotted
  EXPECT_NE(html.find("<img src=\"frames.png\""), std::string::npos);
  EXPECT_NE(html.find("<th>abs_rel</th>"), std::string::npos);
  // The page opens with the results and the pictures; the curves come after them.
  const size_t curves = md.find("## Training curves");
  ASSERT_NE(curves, std::string::npos);
  EXPECT_LT(md.find("| abs_rel |"), curves);
  EXPECT_LT(md.find("frames.png"), curves);
  EXPECT_LT(md.find("trajectory.png"), curves);

  // The grid: 3 columns (input, ground truth, prediction) x 2 rows of 400-wide cells.
  cv::Mat grid = cv::imread((out / "frames.png").string());
  ASSERT_FALSE(grid.empty());
  EXPECT_EQ(grid.cols, 6 + 3 * (400 + 6));
  EXPECT_EQ(grid.rows, 6 + 28 + 2 * (133 + 6));  // 40 x 120 scaled to 400 wide: 133 rows
}

TEST(EvalReport, ReadErrorsNameTheFile) {
  TempDir dir("report_err");
  std::ofstream(dir.path / "log.jsonl") << "{\"step\": 1, \"loss\": 2}\nnot json\n";
  try {
    read_json_lines((dir.path / "log.jsonl").string());
    FAIL();
  } catch (const vkdba::Error& e) {
    EXPECT_NE(std::string(e.what()).find("log.jsonl:2"), std::string::npos) << e.what();
  }
  ReportInputs in;
  in.frames = {ReportFrame{"x", {}, {}, {}, (dir.path / "missing.png").string(), "", ""}};
  EXPECT_THROW(write_report(in, (dir.path / "out").string()), vkdba::Error);
}
