#pragma once
// "KEY: values" text files (KITTI raw calibration, KITTI odometry calib.txt). Keys keep their
// file order and line number, so every error names the file, the key and the line.
#include <Eigen/Core>
#include <string>
#include <string_view>
#include <vector>

namespace vkdba::data {

class CalibText {
 public:
  // A line without ':' or with an empty key, or a key given twice, is an error.
  static CalibText parse(std::string_view text, const std::string& source);
  static CalibText read(const std::string& path);

  bool has(const std::string& key) const;
  const std::string& value(const std::string& key) const;  // raw text after "KEY: "
  // Exactly n numbers (n = 0: any count, at least one).
  std::vector<double> numbers(const std::string& key, size_t n) const;
  double number(const std::string& key) const { return numbers(key, 1)[0]; }
  Eigen::Matrix3d mat3(const std::string& key) const;
  Eigen::Vector3d vec3(const std::string& key) const;
  Eigen::Vector2d vec2(const std::string& key) const;
  Eigen::Matrix<double, 3, 4> mat34(const std::string& key) const;

  // For writing: appended in order ("KEY: value").
  void set(const std::string& key, const std::string& value);
  std::string text() const;
  const std::string& source() const { return source_; }
  std::vector<std::string> keys() const;

 private:
  struct Entry {
    std::string key, value;
    int line;
  };
  const Entry& entry(const std::string& key) const;
  std::vector<Entry> entries_;
  std::string source_;
};

}  // namespace vkdba::data
