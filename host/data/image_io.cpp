#include "host/data/image_io.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "host/common/error.h"
#include "host/data/text.h"

namespace vkdba::data {

namespace {

std::vector<uchar> read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail("cannot open image ", path, " (missing or unreadable)");
  in.seekg(0, std::ios::end);
  auto n = static_cast<std::streamoff>(in.tellg());
  in.seekg(0);
  if (n <= 0) fail("image ", path, " is empty");
  std::vector<uchar> buf(static_cast<size_t>(n));
  in.read(reinterpret_cast<char*>(buf.data()), n);
  if (!in) fail("error reading image ", path);
  return buf;
}

bool is_png(const std::vector<uchar>& b) {
  static const uchar sig[8] = {0x89, 'P', 'N', 'G', 0x0d, 0x0a, 0x1a, 0x0a};
  return b.size() >= 8 && std::memcmp(b.data(), sig, 8) == 0;
}
bool is_jpeg(const std::vector<uchar>& b) { return b.size() >= 3 && b[0] == 0xff && b[1] == 0xd8 && b[2] == 0xff; }

// Decoders fill a truncated file with grey and only warn, so completeness is checked here.
void check_complete(const std::vector<uchar>& b, const std::string& path) {
  if (is_png(b)) {
    // The last chunk must be IEND: length 0, "IEND", CRC.
    static const uchar iend[8] = {0, 0, 0, 0, 'I', 'E', 'N', 'D'};
    if (b.size() < 8 + 12 || std::memcmp(b.data() + b.size() - 12, iend, 8) != 0)
      fail("image ", path, " is truncated (PNG without its IEND chunk, ", b.size(), " bytes)");
  } else if (is_jpeg(b)) {
    // The end-of-image marker FF D9, allowing a little trailing padding.
    size_t lo = b.size() > 64 ? b.size() - 64 : 0;
    bool found = false;
    for (size_t i = b.size() - 1; i > lo; --i)
      if (b[i - 1] == 0xff && b[i] == 0xd9) { found = true; break; }
    if (!found) fail("image ", path, " is truncated (JPEG without its end marker, ", b.size(), " bytes)");
  }
}

cv::Mat decode_any(const std::string& path) {
  std::vector<uchar> b = read_bytes(path);
  check_complete(b, path);
  cv::Mat m;
  try {
    m = cv::imdecode(b, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    fail("cannot decode image ", path, ": ", e.what());
  }
  if (m.empty()) fail("cannot decode image ", path, " (not a PNG or JPEG, or corrupt)");
  return m;
}

// Any decoded layout -> BGR of the same depth.
cv::Mat to_bgr(const cv::Mat& m) {
  cv::Mat out;
  if (m.channels() == 1) cv::cvtColor(m, out, cv::COLOR_GRAY2BGR);
  else if (m.channels() == 4) cv::cvtColor(m, out, cv::COLOR_BGRA2BGR);
  else if (m.channels() == 3) out = m;
  else fail("unsupported channel count ", m.channels());
  return out;
}

}  // namespace

bool has_image_extension(const std::string& path) {
  auto dot = path.find_last_of('.');
  if (dot == std::string::npos) return false;
  std::string e = path.substr(dot + 1);
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return std::tolower(c); });
  return e == "png" || e == "jpg" || e == "jpeg";
}

cv::Mat load_image(const std::string& path) {
  cv::Mat m = decode_any(path);
  cv::Mat rgb;
  try {
    rgb = to_bgr(m);
  } catch (const Error& e) {
    fail("image ", path, ": ", e.what());
  }
  cv::cvtColor(rgb, rgb, cv::COLOR_BGR2RGB);  // before the conversion: on the smaller buffer
  const double scale = rgb.depth() == CV_16U ? 1.0 / 65535.0 : rgb.depth() == CV_8U ? 1.0 / 255.0 : 1.0;
  cv::Mat f;
  rgb.convertTo(f, CV_32F, scale);
  return f;
}

cv::Mat load_image_u8(const std::string& path) {
  cv::Mat m = decode_any(path);
  cv::Mat bgr = to_bgr(m), rgb;
  if (bgr.depth() != CV_8U) bgr.convertTo(bgr, CV_8U, bgr.depth() == CV_16U ? 1.0 / 257.0 : 255.0);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

cv::Mat load_image_gray(const std::string& path) {
  cv::Mat m = decode_any(path), g;
  if (m.channels() == 3) cv::cvtColor(m, g, cv::COLOR_BGR2GRAY);
  else if (m.channels() == 4) cv::cvtColor(m, g, cv::COLOR_BGRA2GRAY);
  else g = m;
  if (g.depth() != CV_8U) g.convertTo(g, CV_8U, g.depth() == CV_16U ? 1.0 / 257.0 : 255.0);
  return g;
}

cv::Size image_size(const std::string& path) {
  std::vector<uchar> b = read_bytes(path);
  if (is_png(b) && b.size() >= 24) {
    auto be32 = [&](size_t o) {
      return (uint32_t(b[o]) << 24) | (uint32_t(b[o + 1]) << 16) | (uint32_t(b[o + 2]) << 8) | b[o + 3];
    };
    return cv::Size(static_cast<int>(be32(16)), static_cast<int>(be32(20)));
  }
  check_complete(b, path);
  cv::Mat m = cv::imdecode(b, cv::IMREAD_UNCHANGED);
  if (m.empty()) fail("cannot decode image ", path);
  return m.size();
}

void save_image(const std::string& path, const cv::Mat& rgb) {
  VKDBA_CHECK(rgb.type() == CV_8UC3 || rgb.type() == CV_32FC3, "save_image ", path,
              ": expected CV_8UC3 or CV_32FC3, got type ", rgb.type());
  cv::Mat u8 = rgb, bgr;
  if (rgb.type() == CV_32FC3) rgb.convertTo(u8, CV_8U, 255.0);
  cv::cvtColor(u8, bgr, cv::COLOR_RGB2BGR);
  std::vector<uchar> buf;
  bool jpg = path.size() > 4 && (path.substr(path.size() - 4) == ".jpg" || path.substr(path.size() - 5) == ".jpeg");
  std::vector<int> params = jpg ? std::vector<int>{cv::IMWRITE_JPEG_QUALITY, 95}
                                : std::vector<int>{cv::IMWRITE_PNG_COMPRESSION, 1};
  if (!cv::imencode(jpg ? ".jpg" : ".png", bgr, buf, params)) fail("cannot encode image ", path);
  write_binary_file(path, buf.data(), buf.size());
}

void save_depth_png(const std::string& path, const cv::Mat& depth) {
  VKDBA_CHECK(depth.type() == CV_32F, "save_depth_png ", path, ": expected CV_32F");
  cv::Mat u16(depth.size(), CV_16U);
  for (int y = 0; y < depth.rows; ++y) {
    const float* s = depth.ptr<float>(y);
    uint16_t* d = u16.ptr<uint16_t>(y);
    for (int x = 0; x < depth.cols; ++x) {
      double v = s[x] > 0 && std::isfinite(s[x]) ? std::nearbyint(s[x] * kDepthPngScale) : 0.0;
      d[x] = static_cast<uint16_t>(v > 65535 ? 0 : v);  // too far to store: no value
    }
  }
  std::vector<uchar> buf;
  if (!cv::imencode(".png", u16, buf, {cv::IMWRITE_PNG_COMPRESSION, 1})) fail("cannot encode ", path);
  write_binary_file(path, buf.data(), buf.size());
}

cv::Mat load_depth_png(const std::string& path) {
  cv::Mat m = decode_any(path);
  if (m.type() != CV_16UC1) fail("depth map ", path, " is not a 16-bit single-channel PNG");
  cv::Mat d;
  m.convertTo(d, CV_32F, 1.0 / kDepthPngScale);
  return d;
}

}  // namespace vkdba::data
