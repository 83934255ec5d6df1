#pragma once
// Text helpers shared by the parsers: every parser takes its text as a string (so fuzzing needs
// no files) plus the name of its source for messages.
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace vkdba::data {

struct Line {
  int number;  // 1-based
  std::string_view text;
};

// Lines of a text; "\r\n" and "\n" both end a line; a final empty line is not reported.
std::vector<Line> split_lines(std::string_view text);
// Tokens separated by spaces or tabs.
std::vector<std::string_view> split_ws(std::string_view s);
std::string_view trim(std::string_view s);

// Whole-token numbers: false on anything else (trailing characters, empty, out of range,
// non-finite values).
bool parse_double(std::string_view tok, double& out);
bool parse_int64(std::string_view tok, int64_t& out);

// Files. Errors name the path.
std::string read_text_file(const std::string& path);
// Written to path + ".tmp" and renamed; parent folders are created.
void write_text_file(const std::string& path, const std::string& text);
void write_binary_file(const std::string& path, const void* data, size_t bytes);
void make_dirs(const std::string& path);

// "%e" formatting (7 significant digits, lowercase exponent), as the KITTI files are written.
std::string fmt_e(double v);
// Values joined by single spaces, each with fmt_e.
std::string fmt_e_list(const double* v, size_t n);
// Shortest text that reads back to exactly v.
std::string fmt_exact(double v);

}  // namespace vkdba::data
