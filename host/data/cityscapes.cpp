#include "host/data/cityscapes.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>

#include "host/common/error.h"
#include "host/data/text.h"

namespace vkdba::data {

namespace fs = std::filesystem;

Eigen::Matrix3d CityscapesCamera::K() const {
  Eigen::Matrix3d k;
  k << fx, 0, u0, 0, fy, v0, 0, 0, 1;
  return k;
}

CityscapesCamera parse_cityscapes_camera(std::string_view text, const std::string& source) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text.begin(), text.end());
  } catch (const std::exception& e) {
    fail("camera file ", source, " is not valid JSON: ", e.what());
  }
  if (!j.is_object() || !j.contains("intrinsic") || !j["intrinsic"].is_object())
    fail("camera file ", source, ": key 'intrinsic' missing");
  auto num = [&](const nlohmann::json& o, const char* group, const char* key, bool required) -> double {
    if (!o.contains(key)) {
      if (required) fail("camera file ", source, ": key '", group, ".", key, "' missing");
      return 0.0;
    }
    const auto& v = o[key];
    if (!v.is_number()) fail("camera file ", source, ": key '", group, ".", key, "' is not a number");
    double d = v.get<double>();
    if (!std::isfinite(d)) fail("camera file ", source, ": key '", group, ".", key, "' is not finite");
    return d;
  };
  CityscapesCamera c;
  const auto& in = j["intrinsic"];
  c.fx = num(in, "intrinsic", "fx", true);
  c.fy = num(in, "intrinsic", "fy", true);
  c.u0 = num(in, "intrinsic", "u0", true);
  c.v0 = num(in, "intrinsic", "v0", true);
  if (!(c.fx > 0) || !(c.fy > 0)) fail("camera file ", source, ": focal lengths must be positive");
  if (j.contains("extrinsic") && j["extrinsic"].is_object()) {
    const auto& ex = j["extrinsic"];
    c.baseline = num(ex, "extrinsic", "baseline", false);
    c.pitch = num(ex, "extrinsic", "pitch", false);
    c.roll = num(ex, "extrinsic", "roll", false);
    c.yaw = num(ex, "extrinsic", "yaw", false);
    c.x = num(ex, "extrinsic", "x", false);
    c.y = num(ex, "extrinsic", "y", false);
    c.z = num(ex, "extrinsic", "z", false);
  }
  return c;
}

CityscapesCamera read_cityscapes_camera(const std::string& path) {
  return parse_cityscapes_camera(read_text_file(path), path);
}

std::string format_cityscapes_camera(const CityscapesCamera& c) {
  nlohmann::ordered_json j;
  j["extrinsic"] = {{"baseline", c.baseline}, {"pitch", c.pitch}, {"roll", c.roll}, {"x", c.x},
                    {"y", c.y},               {"yaw", c.yaw},     {"z", c.z}};
  j["intrinsic"] = {{"fx", c.fx}, {"fy", c.fy}, {"u0", c.u0}, {"v0", c.v0}};
  return j.dump(4) + "\n";
}

static std::string stem(const std::string& city, int64_t seq, int64_t frame) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "_%06lld_%06lld", static_cast<long long>(seq), static_cast<long long>(frame));
  return city + buf;
}

std::string cityscapes_image_path(const std::string& root, const std::string& split, const std::string& city,
                                  int64_t seq, int64_t frame) {
  return (fs::path(root) / "leftImg8bit_sequence" / split / city / (stem(city, seq, frame) + "_leftImg8bit.png")).string();
}

std::string cityscapes_camera_path(const std::string& root, const std::string& split, const std::string& city,
                                   int64_t seq, int64_t frame) {
  return (fs::path(root) / "camera" / split / city / (stem(city, seq, frame) + "_camera.json")).string();
}

std::vector<CityscapesSequence> list_cityscapes_sequences(const std::string& root, const std::string& split) {
  const fs::path dir = fs::path(root) / "leftImg8bit_sequence" / split;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) fail("Cityscapes folder ", dir.string(), " does not exist");
  std::map<std::pair<std::string, int64_t>, std::map<int64_t, std::string>> seqs;
  for (const auto& cdir : fs::directory_iterator(dir)) {
    if (!cdir.is_directory()) continue;
    const std::string city = cdir.path().filename().string();
    for (const auto& f : fs::directory_iterator(cdir.path())) {
      const std::string name = f.path().filename().string();
      const std::string suffix = "_leftImg8bit";
      std::string st = f.path().stem().string();
      if (st.size() < city.size() + 1 + 13 + suffix.size() || st.compare(0, city.size() + 1, city + "_") != 0 ||
          st.compare(st.size() - suffix.size(), suffix.size(), suffix) != 0)
        continue;
      std::string mid = st.substr(city.size() + 1, st.size() - suffix.size() - city.size() - 1);  // "000000_000019"
      long long s, fr;
      char extra;
      if (std::sscanf(mid.c_str(), "%lld_%lld%c", &s, &fr, &extra) != 2) continue;
      seqs[{city, s}][fr] = f.path().string();
    }
  }
  std::vector<CityscapesSequence> out;
  for (auto& [key, frames] : seqs) {
    CityscapesSequence q;
    q.city = key.first;
    q.seq = key.second;
    for (auto& [fr, path] : frames) {
      q.frames.push_back(fr);
      q.images.push_back(path);
      if (q.camera.empty()) {
        std::string cam = cityscapes_camera_path(root, split, q.city, q.seq, fr);
        if (fs::exists(cam)) q.camera = cam;
      }
    }
    if (q.camera.empty()) {
      // The camera archive holds one file per sequence (its annotated frame); take any of them.
      const fs::path cdir = fs::path(root) / "camera" / split / q.city;
      const std::string prefix = stem(q.city, q.seq, 0).substr(0, q.city.size() + 8);
      if (fs::is_directory(cdir, ec))
        for (const auto& f : fs::directory_iterator(cdir))
          if (f.path().filename().string().rfind(prefix, 0) == 0) { q.camera = f.path().string(); break; }
    }
    if (q.camera.empty())
      fail("Cityscapes sequence ", q.city, " ", q.seq, " has no camera json under ",
           (fs::path(root) / "camera" / split / q.city).string());
    out.push_back(std::move(q));
  }
  if (out.empty()) fail("no Cityscapes sequences under ", dir.string());
  return out;
}

int cityscapes_kept_rows(int height) { return height - static_cast<int>(height * kCityscapesHoodFraction); }

cv::Mat crop_hood(const cv::Mat& image) { return image.rowRange(0, cityscapes_kept_rows(image.rows)).clone(); }

}  // namespace vkdba::data
