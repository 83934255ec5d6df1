#include "host/eval/infer_io.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <set>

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

namespace {

fs::path absolute_normal(const fs::path& p) { return fs::absolute(p).lexically_normal(); }

fs::path common_folder(const fs::path& a, const fs::path& b) {
  fs::path out;
  for (auto i = a.begin(), j = b.begin(); i != a.end() && j != b.end() && *i == *j; ++i, ++j) out /= *i;
  return out;
}

// A video's frames are named <name>_<frame:06d>: does image name n fall among them?
bool among_video_frames(const std::string& n, const std::set<std::string>& videos) {
  if (n.size() < 8 || n[n.size() - 7] != '_') return false;
  for (size_t k = n.size() - 6; k < n.size(); ++k)
    if (!std::isdigit(static_cast<unsigned char>(n[k]))) return false;
  return videos.count(n.substr(0, n.size() - 7)) != 0;
}

// Which items' names collide with another's (equal, or an image among a video's frame names).
std::vector<bool> clashes(const std::vector<InputItem>& items) {
  std::map<std::string, int> count;
  std::set<std::string> videos;
  for (const auto& it : items) {
    ++count[it.name];
    if (it.kind == InputItem::Kind::kVideo) videos.insert(it.name);
  }
  std::vector<bool> out(items.size(), false);
  std::set<std::string> hit_videos;
  for (size_t i = 0; i < items.size(); ++i) {
    out[i] = count[items[i].name] > 1;
    if (items[i].kind == InputItem::Kind::kImage && among_video_frames(items[i].name, videos)) {
      out[i] = true;
      hit_videos.insert(items[i].name.substr(0, items[i].name.size() - 7));
    }
  }
  for (size_t i = 0; i < items.size(); ++i)
    if (items[i].kind == InputItem::Kind::kVideo && hit_videos.count(items[i].name)) out[i] = true;
  return out;
}

// Names each item by its stem, then lengthens the names that collide (InputItem::name) until
// none does: each round lengthens at least one name, and the longest (the path with its
// extension) are distinct for distinct files, so this ends.
void assign_names(std::vector<InputItem>& items) {
  if (items.empty()) return;
  std::vector<fs::path> abs;
  for (const auto& it : items) abs.push_back(absolute_normal(it.path));
  fs::path base = abs[0].parent_path();
  for (const auto& p : abs) base = common_folder(base, p.parent_path());
  std::vector<int> level(items.size(), 0);
  for (;;) {
    for (size_t i = 0; i < items.size(); ++i) {
      const fs::path rel = abs[i].lexically_relative(base);
      items[i].name = level[i] == 0 ? abs[i].stem().string()
                    : level[i] == 1 ? (rel.parent_path() / rel.stem()).generic_string()
                                    : rel.generic_string();
    }
    const std::vector<bool> clash = clashes(items);
    bool longer = false;
    for (size_t i = 0; i < items.size(); ++i) {
      if (!clash[i] || level[i] == 2) continue;
      ++level[i];
      longer = true;
    }
    if (longer) continue;
    for (size_t i = 0; i < items.size(); ++i)
      if (clash[i])
        fail("input ", items[i].path, " would write outputs named '", items[i].name,
             "' as another input does; rename one of them");
    return;
  }
}

// NaNs and infinities of a single-channel map (others are refused by write_prediction).
int64_t count_non_finite(const cv::Mat& m) {
  if (m.empty() || m.channels() != 1) return 0;
  cv::Mat d;
  m.convertTo(d, CV_64F);
  int64_t n = 0;
  for (auto it = d.begin<double>(); it != d.end<double>(); ++it) n += !std::isfinite(*it);
  return n;
}

}  // namespace

std::vector<InputItem> enumerate_inputs(const std::vector<std::string>& paths, std::vector<std::string>* duplicates) {
  std::vector<InputItem> items;
  std::map<std::string, std::string> seen;  // resolved path -> the path it was first met as
  auto add_file = [&](const fs::path& p) {
    std::error_code ec;
    fs::path key = fs::weakly_canonical(p, ec);
    if (ec) key = absolute_normal(p);
    auto [first, fresh] = seen.emplace(key.string(), p.string());
    if (!fresh) {
      if (duplicates)
        duplicates->push_back(p.string() + (p.string() == first->second ? " (given twice)" : " (the same file as " + first->second + ")"));
      return;
    }
    InputItem it;
    it.path = p.string();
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
  assign_names(items);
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
  if (base.parent_path() != fs::path(out_dir)) fs::create_directories(base.parent_path());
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
  InferStats st;
  FrameReader reader(enumerate_inputs(inputs, &st.duplicates), o.video_stride);
  for (const auto& d : st.duplicates) std::cerr << "infer: skipping " << d << "\n";
  int64_t total = reader.expected_frames();
  if (o.max_frames >= 0) total = std::min(total, o.max_frames);
  std::unique_ptr<Progress> bar;
  if (o.progress) bar = std::make_unique<Progress>("infer", total);
  std::set<std::string> names;  // a last guard: never two frames to one name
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
      const int64_t bad = count_non_finite(depth[i]);
      if (bad > 0)
        fail("the depth predicted for ", batch[i].name, " holds ", bad, " non-finite values of ", depth[i].total(),
             ": the weights or the predictor are broken; nothing was written for it");
      if (!names.insert(batch[i].name).second) fail("two frames would be written as ", batch[i].name);
    }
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
