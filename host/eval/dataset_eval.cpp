#include "host/eval/dataset_eval.h"

#include <cstring>
#include <filesystem>

#include "host/common/error.h"
#include "host/common/file_io.h"
#include "host/data/kitti_raw.h"
#include "host/data/text.h"
#include "host/eval/depth_io.h"
#include "host/eval/plot.h"

namespace vkdba::eval {

namespace fs = std::filesystem;

namespace {

constexpr char kMagic[8] = {'v', 'k', 'd', 'b', 'a', 'g', 't', '1'};

uint64_t fnv(const void* data, size_t n, uint64_t h = 1469598103934665603ull) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  return h;
}

std::string cache_name(const std::string& bin, const data::KittiCalib& calib, int cam) {
  std::error_code ec;
  const std::string abs = fs::weakly_canonical(fs::absolute(bin), ec).string();
  const auto size = fs::file_size(bin, ec);
  const auto time = fs::last_write_time(bin, ec).time_since_epoch().count();
  uint64_t h = fnv(abs.data(), abs.size());
  h = fnv(&size, sizeof size, h);
  h = fnv(&time, sizeof time, h);
  const Eigen::Matrix<double, 3, 4> P = calib.velo_to_image(cam);
  h = fnv(P.data(), sizeof(double) * 12, h);
  const int wh[2] = {calib.width(cam), calib.height(cam)};
  h = fnv(wh, sizeof wh, h);
  char name[48];
  std::snprintf(name, sizeof name, "gt_%016llx.bin", static_cast<unsigned long long>(h));
  return name;
}

// Layout: magic, int32 rows, cols, count, then count (uint32 pixel, float depth) pairs.
std::string encode(const cv::Mat& gt) {
  std::string s(kMagic, sizeof kMagic);
  auto put = [&](const void* p, size_t n) { s.append(static_cast<const char*>(p), n); };
  const int32_t head[3] = {gt.rows, gt.cols, cv::countNonZero(gt)};
  put(head, sizeof head);
  for (int y = 0; y < gt.rows; ++y)
    for (int x = 0; x < gt.cols; ++x)
      if (const float v = gt.at<float>(y, x); v != 0) {
        const uint32_t i = static_cast<uint32_t>(y) * static_cast<uint32_t>(gt.cols) + static_cast<uint32_t>(x);
        put(&i, 4);
        put(&v, 4);
      }
  return s;
}

// An empty Mat when the file is not a whole cache entry.
cv::Mat decode(const std::string& s) {
  int32_t head[3];
  if (s.size() < sizeof kMagic + sizeof head || std::memcmp(s.data(), kMagic, sizeof kMagic) != 0) return {};
  std::memcpy(head, s.data() + sizeof kMagic, sizeof head);
  const size_t at = sizeof kMagic + sizeof head;
  if (head[0] <= 0 || head[1] <= 0 || head[2] < 0 || s.size() != at + 8 * static_cast<size_t>(head[2])) return {};
  cv::Mat gt = cv::Mat::zeros(head[0], head[1], CV_32F);
  const size_t total = gt.total();
  for (int32_t k = 0; k < head[2]; ++k) {
    uint32_t i;
    float v;
    std::memcpy(&i, s.data() + at + 8 * static_cast<size_t>(k), 4);
    std::memcpy(&v, s.data() + at + 8 * static_cast<size_t>(k) + 4, 4);
    if (i >= total) return {};
    gt.at<float>(static_cast<int>(i / static_cast<uint32_t>(head[1])), static_cast<int>(i % static_cast<uint32_t>(head[1]))) = v;
  }
  return gt;
}

}  // namespace

cv::Mat lidar_ground_truth(const std::string& root, const data::SplitEntry& e, const data::KittiCalib& calib,
                           const std::string& cache_dir) {
  const std::string bin =
      (fs::path(root) / e.folder / "velodyne_points" / "data" / (data::frame_name(e.frame) + ".bin")).string();
  std::string cached;
  if (!cache_dir.empty()) {
    cached = (fs::path(cache_dir) / cache_name(bin, calib, e.cam())).string();
    std::error_code ec;
    if (fs::is_regular_file(cached, ec)) {
      cv::Mat gt = decode(data::read_text_file(cached));
      if (gt.rows == calib.height(e.cam()) && gt.cols == calib.width(e.cam())) return gt;
    }
  }
  const std::vector<float> pts = data::read_velodyne(bin);
  cv::Mat gt = data::gt_depth_from_points(calib, pts.data(), pts.size() / 4, e.cam());
  if (!cached.empty()) {
    data::make_dirs(cache_dir);
    io::write_file_atomic(cached, encode(gt));
  }
  return gt;
}

std::vector<std::string> write_sequence_outputs(const std::vector<OdometryEvalResult>& results,
                                                const std::string& out_dir) {
  std::vector<std::string> files;
  for (const OdometryEvalResult& r : results) {
    for (auto& f : write_odometry_trajectories(r, out_dir)) files.push_back(f);
    PoseList pred = relative_to_first(r.pred_trajectory);
    if (pred.size() == r.gt_trajectory.size()) {
      const double s = alignment_scale(r.gt_trajectory, pred);
      for (auto& m : pred) m.block<3, 1>(0, 3) *= s;
    }
    PlotOptions o;
    o.title = "Sequence " + r.sequence + ": 5-frame ATE " + std::to_string(r.ate.mean).substr(0, 6) + " (top view)";
    o.width = 600;
    o.height = 600;
    files.push_back((fs::path(out_dir) / ("trajectory_" + r.sequence + ".png")).string());
    write_image(files.back(), plot_trajectories_top({r.gt_trajectory, pred}, {"ground truth", "prediction"}, o));
  }
  return files;
}

}  // namespace vkdba::eval
