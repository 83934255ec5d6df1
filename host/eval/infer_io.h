#pragma once
// Inference plumbing, independent of the network: enumerate inputs (image files, folders of
// images, videos), read frames as RGB float, call a depth predictor in batches, and write each
// prediction as a 16-bit PNG, a float .npy and a colourised disparity PNG, with a progress bar.
// No two outputs share a name, and a file given twice is processed once.
#include <opencv2/core.hpp>
#include <opencv2/videoio.hpp>

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace vkdba::eval {

// rgb: CV_32FC3 in [0,1] (any size) -> CV_32F depth in metres (any size; written as is).
using DepthPredictor = std::function<cv::Mat(const cv::Mat& rgb)>;
// A batch of frames -> one depth per frame, in order.
using BatchDepthPredictor = std::function<std::vector<cv::Mat>(const std::vector<cv::Mat>& rgb)>;
// Runs a per-frame predictor over a batch.
BatchDepthPredictor batch_of(DepthPredictor single);

struct InputItem {
  enum class Kind { kImage, kVideo } kind = Kind::kImage;
  std::string path;
  // Output name (relative to the output folder): the file stem where it is unique; where stems
  // collide, the path relative to the inputs' deepest common folder without its extension
  // ("a/0000000001": a subfolder of the output folder), and with it where that still collides
  // ("a.png", "a.jpg"). Videos add _<frame:06d> per frame, so a video "clip" also collides with
  // an image named "clip_000003".
  std::string name;
};

bool has_video_extension(const std::string& path);  // .mp4 .avi .mkv .mov .webm (any case)
// Expands each path: an image file, a folder (its images, sorted by name, not recursive; videos
// in it are included too) or a video file, and names the outputs (InputItem::name). A file met
// twice (given twice, or given and inside a given folder; compared after resolving links) is
// kept once and, when duplicates is set, listed there as "<path> (the same file as <first>)" or "<path> (given twice)".
// Fails naming a path that does not exist or is neither.
std::vector<InputItem> enumerate_inputs(const std::vector<std::string>& paths,
                                        std::vector<std::string>* duplicates = nullptr);

struct Frame {
  std::string name;  // output stem
  cv::Mat rgb;       // CV_32FC3 RGB in [0,1]
};

// BGR bytes (as OpenCV decodes) -> RGB float in [0,1].
cv::Mat bgr8_to_rgb_float(const cv::Mat& bgr);

// Reads the frames of a list of inputs one after another.
class FrameReader {
 public:
  explicit FrameReader(std::vector<InputItem> items, int video_stride = 1);
  bool next(Frame& out);  // false at the end
  // Frames expected in all (videos report their frame count, which some containers guess).
  int64_t expected_frames() const { return expected_; }

 private:
  std::vector<InputItem> items_;
  size_t index_ = 0;
  int stride_ = 1;
  int64_t expected_ = 0, video_frame_ = 0;
  std::unique_ptr<cv::VideoCapture> video_;
};

struct InferOptions {
  std::string out_dir;
  int batch_size = 4;
  bool write_png16 = true;    // <name>_depth.png  (uint16, depth * 256)
  bool write_npy = true;      // <name>_depth.npy  (float32 metres)
  bool write_color = true;    // <name>_disp.png   (colourised disparity)
  int64_t max_frames = -1;    // stop after this many frames (-1: all)
  int video_stride = 1;       // every n-th video frame
  bool progress = true;
};

struct InferStats {
  int64_t frames = 0;
  double seconds = 0;
  std::vector<std::string> written;     // every file written, in order (no two alike)
  std::vector<std::string> duplicates;  // inputs skipped as the same file as an earlier one
};

// Writes one prediction with the enabled writers (creating the subfolder a name may have);
// returns the files written.
std::vector<std::string> write_prediction(const std::string& out_dir, const std::string& name,
                                          const cv::Mat& depth, const InferOptions& opts);

// Fails, before writing anything of the batch, when a prediction holds a NaN or an infinity
// (broken weights), naming the frame.
InferStats run_inference(const std::vector<std::string>& inputs, const BatchDepthPredictor& predict,
                         const InferOptions& opts);

}  // namespace vkdba::eval
