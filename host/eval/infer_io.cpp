#include "host/eval/infer_io.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>

#include "host/common/error.h"
#include "host/common/progress.h"
#include "host/data/image_io.h"
#include "host/eval/depth_io.h"

namespace vkdba::eval {
namespace fs = std::filesystem;

BatchDepthPredictor batch_of(DepthPredictor single) {
  VKDBA_CHECK(static_cast<bool>(single), "batch_of: empty depth predictor");
  return [single = std::move(single)](const std::vector<cv::Mat>& frames) {
    std::vector<cv::Mat> out;
    out.reserve(frames.size());
    for (const auto& f : frames) out.push_back(single(f));
    return out;
  };
}

bool has_video_extension(const std::string& path) {
  std::string e = fs::path(path).extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return std::tolower(c); });
  return e == ".mp4" || e == ".avi" || e == ".mkv" || e == ".mov" || e == ".webm";
}

std::vector<InputItem> enumerate_inputs(const std::vector<std::string>& paths) {
  std::vector<InputItem> items;
  auto add_file = [&](const fs::path& p) {
    InputItem it;
    it.path = p.string();
    it.name = p.stem().string();
    it.kind = has_video_extension(it.path) ? InputItem::Kind::kVideo : InputItem::Kind::kImage;
    items.push_back(it);
  };
  for (const auto& s : paths) {
    fs::path p(s);
    std::error_code ec;
    VKDBA_CHECK(fs::exists(p, ec), "input ", s, " does not exist");
    if (fs::is_directory(p, ec)) {
      std::vector<fs::path> files;
      for (const auto& e : fs::directory_iterator(p)) {
        if (!e.is_regular_file()) continue;
        std::string f = e.path().string();
        if (data::has_image_extension(f) || has_video_extension(f)) files.push_back(e.path());
      }
      std::sort(files.begin(), files.end());
      VKDBA_CHECK(!files.empty(), "input folder ", s, " holds no image (.png .jpg .jpeg) or video");
      for (const auto& f : files) add_file(f);
    } else {
      VKDBA_CHECK(data::has_image_extension(s) || has_video_extension(s), "input ", s,
                  " is neither an image (.png .jpg .jpeg) nor a video (.mp4 .avi .mkv .mov .webm)");
      add_file(p);
    }
  }
  // Same stems from different folders (image_02/data/0000000001.png of two drives): prefix
  // the parent folder names until the names are unique.
  for (int depth = 1; depth < 8; ++depth) {
    std::map<std::string, int> count;
    for (const auto& it : items) ++count[it.name];
    bool clash = false;
    for (auto& it : items) {
      if (count[it.name] < 2) continue;
      clash = true;
      fs::path parent = fs::path(it.path).parent_path();
      for (int k = 1; k < depth && parent.has_parent_path(); ++k) parent = parent.parent_path();
      it.name = parent.filename().string() + "_" + it.name;
    }
    if (!clash) break;
  }
  return items;
}

cv::Mat bgr8_to_rgb_float(const cv::Mat& bgr) {
  VKDBA_CHECK(!bgr.empty() && bgr.depth() == CV_8U, "frame is empty or not 8-bit");
  cv::Mat rgb, f;
  if (bgr.channels() == 1) cv::cvtColor(bgr, rgb, cv::COLOR_GRAY2RGB);
  else if (bgr.channels() == 4) cv::cvtColor(bgr, rgb, cv::COLOR_BGRA2RGB);
  else cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  rgb.convertTo(f, CV_32FC3, 1.0 / 255.0);
  return f;
}

FrameReader::FrameReader(std::vector<InputItem> items, int video_stride)
    : items_(std::move(items)), stride_(std::max(1, video_stride)) {
  for (const auto& it : items_) {
    if (it.kind == InputItem::Kind::kImage) {
      ++expected_;
    } else {
      cv::VideoCapture v(it.path);
      VKDBA_CHECK(v.isOpened(), "cannot open video ", it.path);
      auto n = static_cast<int64_t>(v.get(cv::CAP_PROP_FRAME_COUNT));
      expected_ += n > 0 ? (n + stride_ - 1) / stride_ : 0;
    }
  }
}

bool FrameReader::next(Frame& out) {
  while (index_ < items_.size()) {
    const InputItem& it = items_[index_];
    if (it.kind == InputItem::Kind::kImage) {
      out.name = it.name;
      out.rgb = data::load_image(it.path);
      ++index_;
      return true;
    }
    if (!video_) {
      video_ = std::make_unique<cv::VideoCapture>(it.path);
      VKDBA_CHECK(video_->isOpened(), "cannot open video ", it.path);
      video_frame_ = 0;
    }
    cv::Mat bgr;
    while (video_->read(bgr)) {
      int64_t k = video_frame_++;
      if (k % stride_ != 0) continue;
      char suffix[32];
      std::snprintf(suffix, sizeof suffix, "_%06lld", static_cast<long long>(k));
      out.name = it.name + suffix;
      out.rgb = bgr8_to_rgb_float(bgr);
      return true;
    }
    video_.reset();
    ++index_;
  }
  return false;
}

std::vector<std::string> write_prediction(const std::string& out_dir, const std::string& name,
                                          const cv::Mat& depth, const InferOptions& o) {
  VKDBA_CHECK(!depth.empty() && depth.channels() == 1, "prediction for ", name,
              " is not a single-channel depth map");
  std::vector<std::string> files;
  fs::path base = fs::path(out_dir) / name;
  if (o.write_png16) {
    files.push_back(base.string() + "_depth.png");
    write_depth_png16(files.back(), depth);
  }
  if (o.write_npy) {
    files.push_back(base.string() + "_depth.npy");
    write_npy(files.back(), depth);
  }
  if (o.write_color) {
    files.push_back(base.string() + "_disp.png");
    write_disparity_png(files.back(), depth);
  }
  return files;
}

InferStats run_inference(const std::vector<std::string>& inputs, const BatchDepthPredictor& predict,
                         const InferOptions& o) {
  VKDBA_CHECK(static_cast<bool>(predict), "run_inference: no depth predictor");
  VKDBA_CHECK(o.batch_size >= 1, "run_inference: batch size ", o.batch_size, " < 1");
  VKDBA_CHECK(!o.out_dir.empty(), "run_inference: no output folder");
  fs::create_directories(o.out_dir);
  FrameReader reader(enumerate_inputs(inputs), o.video_stride);
  int64_t total = reader.expected_frames();
  if (o.max_frames >= 0) total = std::min(total, o.max_frames);
  std::unique_ptr<Progress> bar;
  if (o.progress) bar = std::make_unique<Progress>("infer", total);
  InferStats st;
  auto t0 = std::chrono::steady_clock::now();
  std::vector<Frame> batch;
  auto flush = [&] {
    if (batch.empty()) return;
    std::vector<cv::Mat> rgb;
    for (const auto& f : batch) rgb.push_back(f.rgb);
    std::vector<cv::Mat> depth = predict(rgb);
    VKDBA_CHECK(depth.size() == batch.size(), "depth predictor returned ", depth.size(),
                " maps for a batch of ", batch.size(), " frames");
    for (size_t i = 0; i < batch.size(); ++i) {
      auto w = write_prediction(o.out_dir, batch[i].name, depth[i], o);
      st.written.insert(st.written.end(), w.begin(), w.end());
    }
    st.frames += static_cast<int64_t>(batch.size());
    batch.clear();
    if (bar) bar->update(st.frames);
  };
  Frame f;
  while ((o.max_frames < 0 || st.frames + static_cast<int64_t>(batch.size()) < o.max_frames) &&
         reader.next(f)) {
    batch.push_back(f);
    if (static_cast<int>(batch.size()) == o.batch_size) flush();
  }
  flush();
  st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (bar) bar->finish();
  return st;
}

}  // namespace vkdba::eval
