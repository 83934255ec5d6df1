#include "host/eval/baselines.h"

#include <filesystem>
#include <map>

#include "host/common/error.h"
#include "host/data/image_io.h"
#include "host/data/kitti_calib.h"
#include "host/data/kitti_raw.h"

namespace vkdba::eval {
namespace fs = std::filesystem;

MeanDepthAccumulator::MeanDepthAccumulator(double cap) : cap_(cap) {
  VKDBA_CHECK(cap > 0, "mean depth map: cap ", cap, " is not positive");
}

void MeanDepthAccumulator::add(const cv::Mat& depth) {
  VKDBA_CHECK(depth.type() == CV_32F, "mean depth map: depth map ", count_ + 1, " is not CV_32F (type ", depth.type(), ")");
  if (count_ == 0) {
    sum_ = cv::Mat::zeros(depth.size(), CV_64F);
    n_ = cv::Mat::zeros(depth.size(), CV_64F);
  }
  VKDBA_CHECK(depth.size() == sum_.size(), "mean depth map: depth map ", count_ + 1, " is ", depth.cols, "x",
              depth.rows, ", the first was ", sum_.cols, "x", sum_.rows);
  for (int y = 0; y < depth.rows; ++y) {
    const float* d = depth.ptr<float>(y);
    double* s = sum_.ptr<double>(y);
    double* n = n_.ptr<double>(y);
    for (int x = 0; x < depth.cols; ++x) {
      if (!(d[x] > 0)) continue;  // no value (also NaN)
      s[x] += std::min(static_cast<double>(d[x]), cap_);
      n[x] += 1;
    }
  }
  ++count_;
}

cv::Mat MeanDepthAccumulator::mean() const {
  VKDBA_CHECK(count_ > 0, "mean depth map: no depth maps were added");
  cv::Mat out(sum_.size(), CV_32F);
  for (int y = 0; y < out.rows; ++y) {
    const double* s = sum_.ptr<double>(y);
    const double* n = n_.ptr<double>(y);
    float* o = out.ptr<float>(y);
    for (int x = 0; x < out.cols; ++x) o[x] = static_cast<float>(n[x] > 0 ? s[x] / n[x] : cap_);
  }
  return out;
}

cv::Mat mean_depth_map(const std::vector<cv::Mat>& depths, double cap) {
  MeanDepthAccumulator acc(cap);
  for (const cv::Mat& d : depths) acc.add(d);
  return acc.mean();
}

const char* depth_source_name(DepthSource s) {
  switch (s) {
    case DepthSource::Exact: return "exact";
    case DepthSource::Lidar: return "lidar";
    case DepthSource::Auto: return "auto";
  }
  return "?";
}

namespace {

std::string exact_depth_path(const std::string& root, const data::SplitEntry& e) {
  return (fs::path(root) / e.folder / "exact" / ("depth_0" + std::to_string(e.cam())) / (data::frame_name(e.frame) + ".png"))
      .string();
}

DepthSource resolve(const std::string& root, const data::SplitEntry& first, DepthSource s) {
  if (s != DepthSource::Auto) return s;
  return fs::exists(exact_depth_path(root, first)) ? DepthSource::Exact : DepthSource::Lidar;
}

// Reads the calibration of each date folder once.
struct DepthReader {
  std::string root;
  double cap;
  std::map<std::string, data::KittiCalib> calibs;

  cv::Mat operator()(const data::SplitEntry& e, DepthSource source) {
    VKDBA_CHECK(source != DepthSource::Auto, "split_entry_depth: resolve the source first");
    if (source == DepthSource::Exact) {
      const std::string p = exact_depth_path(root, e);
      if (!fs::exists(p)) fail("exact depth ", p, " of '", e.id(), "' does not exist (only generated datasets have exact/)");
      cv::Mat d = data::load_depth_png(p);
      d.setTo(cv::Scalar(cap), d == 0);  // beyond the PNG's range or the renderer's fog: far
      return d;
    }
    const std::string date = fs::path(e.folder).parent_path().string();
    VKDBA_CHECK(!date.empty(), "split entry '", e.id(), "' has no date folder (expected date/drive)");
    auto it = calibs.find(date);
    if (it == calibs.end()) it = calibs.emplace(date, data::read_kitti_calib((fs::path(root) / date).string())).first;
    const std::string bin = (fs::path(root) / e.folder / "velodyne_points" / "data" / (data::frame_name(e.frame) + ".bin")).string();
    const std::vector<float> pts = data::read_velodyne(bin);
    return data::gt_depth_from_points(it->second, pts.data(), pts.size() / 4, e.cam());
  }
};

}  // namespace

cv::Mat split_entry_depth(const std::string& root, const data::SplitEntry& e, DepthSource source, double cap) {
  DepthReader read{root, cap, {}};
  return read(e, resolve(root, e, source));
}

MeanDepthMap split_mean_depth(const std::string& root, const std::string& split_file, DepthSource source, double cap,
                              int64_t max_entries) {
  const std::vector<data::SplitEntry> entries = data::read_split(split_file);
  MeanDepthMap out;
  out.source = resolve(root, entries.front(), source);
  DepthReader read{root, cap, {}};
  MeanDepthAccumulator acc(cap);
  int64_t n = static_cast<int64_t>(entries.size());
  if (max_entries >= 0) n = std::min(n, max_entries);
  for (int64_t i = 0; i < n; ++i) {
    try {
      acc.add(read(entries[static_cast<size_t>(i)], out.source));
    } catch (const Error& err) {
      fail(split_file, ": entry ", i + 1, ": ", err.what());
    }
  }
  out.map = acc.mean();
  out.frames = acc.count();
  return out;
}

DepthEvalResult evaluate_constant_depth(const std::string& root, const std::string& test_split, const cv::Mat& pred,
                                        const SplitEvalOptions& opts) {
  VKDBA_CHECK(!pred.empty() && pred.type() == CV_32F, "constant depth prediction must be a non-empty CV_32F map");
  return evaluate_depth_split(root, test_split, [&](const cv::Mat&) { return pred; }, opts);
}

DepthEvalResult flat_depth_baseline(const std::string& root, const std::string& test_split, int height, int width,
                                    const SplitEvalOptions& opts) {
  VKDBA_CHECK(height > 0 && width > 0, "flat depth baseline: size ", width, "x", height, " is empty");
  return evaluate_constant_depth(root, test_split, cv::Mat(height, width, CV_32F, cv::Scalar(10.0f)), opts);
}

MeanDepthBaseline mean_depth_baseline(const std::string& root, const std::string& train_split,
                                      const std::string& test_split, DepthSource source, const SplitEvalOptions& opts) {
  MeanDepthBaseline b;
  b.mean = split_mean_depth(root, train_split, source, opts.depth.max_depth);
  b.result = evaluate_constant_depth(root, test_split, b.mean.map, opts);
  return b;
}

}  // namespace vkdba::eval
