#pragma once
// Cityscapes sequences: leftImg8bit_sequence/<split>/<city>/<city>_<seq:06d>_<frame:06d>_leftImg8bit.png
// and camera/<split>/<city>/<city>_<seq>_<frame>_camera.json (intrinsic fx, fy, u0, v0; extrinsic).
#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <string>
#include <string_view>
#include <vector>

namespace vkdba::data {

struct CityscapesCamera {
  double fx = 0, fy = 0, u0 = 0, v0 = 0;
  double baseline = 0, pitch = 0, roll = 0, yaw = 0, x = 0, y = 0, z = 0;  // extrinsic (0 if absent)
  Eigen::Matrix3d K() const;
};
CityscapesCamera parse_cityscapes_camera(std::string_view json, const std::string& source);
CityscapesCamera read_cityscapes_camera(const std::string& path);
std::string format_cityscapes_camera(const CityscapesCamera& c);

struct CityscapesSequence {
  std::string city;
  int64_t seq = 0;
  std::vector<int64_t> frames;       // sorted frame numbers
  std::vector<std::string> images;   // one per frame
  std::string camera;                // the camera json of the sequence (its first frame that has one)
};
// All sequences of a split ("train", "val", "test"), sorted by city and sequence number.
std::vector<CityscapesSequence> list_cityscapes_sequences(const std::string& root, const std::string& split);
std::string cityscapes_image_path(const std::string& root, const std::string& split, const std::string& city,
                                  int64_t seq, int64_t frame);
std::string cityscapes_camera_path(const std::string& root, const std::string& split, const std::string& city,
                                   int64_t seq, int64_t frame);

// The rows kept after cutting away the car's hood: the bottom quarter goes, rows [0, H - H/4).
// Cropping from the top-left keeps the intrinsics unchanged.
constexpr double kCityscapesHoodFraction = 0.25;
int cityscapes_kept_rows(int height);
cv::Mat crop_hood(const cv::Mat& image);

}  // namespace vkdba::data
