#include "host/eval/depth_io.h"

#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <vector>

#include "host/common/error.h"
#include "host/common/file_io.h"
#include "host/eval/colormap.h"

namespace vkdba::eval {

void write_image(const std::string& path, const cv::Mat& img) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::vector<uchar> bytes;
  bool ok = false;
  try {
    ok = !ext.empty() && cv::imencode(ext, img, bytes);
  } catch (const cv::Exception& e) {
    fail("cannot encode image ", path, ": ", e.what());
  }
  VKDBA_CHECK(ok, "cannot encode image ", path, " (an image extension such as .png is needed)");
  io::write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

void write_depth_png16(const std::string& path, const cv::Mat& depth) {
  VKDBA_CHECK(!depth.empty() && depth.channels() == 1, "depth PNG ", path,
              ": expected a non-empty single-channel depth map");
  cv::Mat d;
  depth.convertTo(d, CV_32F);
  data::save_depth_png(path, d);
}

cv::Mat read_depth_png16(const std::string& path) { return data::load_depth_png(path); }

void write_npy(const std::string& path, const cv::Mat& image) {
  VKDBA_CHECK(!image.empty() && image.channels() == 1, "npy ", path,
              ": expected a non-empty single-channel image");
  cv::Mat f;
  image.convertTo(f, CV_32F);
  if (!f.isContinuous()) f = f.clone();
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" +
                       std::to_string(f.rows) + ", " + std::to_string(f.cols) + "), }";
  // Magic (6) + version (2) + length (2) + header + '\n' padded to a multiple of 64.
  size_t total = 10 + header.size() + 1;
  header.append((64 - total % 64) % 64, ' ');
  header.push_back('\n');
  io::AtomicFile o(path);
  const char magic[8] = {'\x93', 'N', 'U', 'M', 'P', 'Y', 1, 0};
  o.write(magic, 8);
  uint16_t len = static_cast<uint16_t>(header.size());
  const char lenb[2] = {static_cast<char>(len & 0xff), static_cast<char>(len >> 8)};
  o.write(lenb, 2);
  o.write(header);
  // float32 in host order; every platform we build for is little-endian, as '<f4' says.
  o.write(f.data, f.total() * 4);
  o.commit();
}

static std::string header_value(const std::string& h, const std::string& key, const std::string& path) {
  size_t k = h.find("'" + key + "'");
  VKDBA_CHECK(k != std::string::npos, "npy ", path, ": header lacks '", key, "'");
  size_t c = h.find(':', k);
  VKDBA_CHECK(c != std::string::npos, "npy ", path, ": malformed header");
  size_t b = h.find_first_not_of(' ', c + 1);
  if (h[b] == '(') return h.substr(b, h.find(')', b) - b + 1);
  if (h[b] == '\'') return h.substr(b + 1, h.find('\'', b + 1) - b - 1);
  return h.substr(b, h.find_first_of(",}", b) - b);
}

cv::Mat read_npy(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  VKDBA_CHECK(in, "cannot open ", path);
  char magic[8];
  in.read(magic, 8);
  VKDBA_CHECK(in && std::memcmp(magic, "\x93NUMPY", 6) == 0, path, " is not a .npy file");
  size_t hlen = 0;
  if (magic[6] == 1) {
    unsigned char b[2];
    in.read(reinterpret_cast<char*>(b), 2);
    hlen = b[0] | (b[1] << 8);
  } else {
    unsigned char b[4];
    in.read(reinterpret_cast<char*>(b), 4);
    hlen = b[0] | (b[1] << 8) | (b[2] << 16) | (static_cast<size_t>(b[3]) << 24);
  }
  std::string h(hlen, '\0');
  in.read(h.data(), static_cast<std::streamsize>(hlen));
  VKDBA_CHECK(in, "npy ", path, ": truncated header");
  std::string descr = header_value(h, "descr", path);
  VKDBA_CHECK(descr == "<f4" || descr == "<f8", "npy ", path, ": dtype ", descr,
              " not supported (float32/float64 little-endian only)");
  VKDBA_CHECK(header_value(h, "fortran_order", path) == "False", "npy ", path,
              ": Fortran order not supported");
  std::string shape = header_value(h, "shape", path);
  int rows = 0, cols = 0;
  VKDBA_CHECK(std::sscanf(shape.c_str(), "(%d, %d)", &rows, &cols) == 2 && rows > 0 && cols > 0,
              "npy ", path, ": shape ", shape, " is not 2-D");
  int type = descr == "<f4" ? CV_32F : CV_64F;
  cv::Mat m(rows, cols, type);
  in.read(reinterpret_cast<char*>(m.data), static_cast<std::streamsize>(m.total() * m.elemSize()));
  VKDBA_CHECK(in, "npy ", path, ": expected ", m.total(), " values, file is short");
  cv::Mat f;
  m.convertTo(f, CV_32F);
  return f;
}

void write_disparity_png(const std::string& path, const cv::Mat& depth) {
  write_image(path, colorize_depth(depth));
}

}  // namespace vkdba::eval
