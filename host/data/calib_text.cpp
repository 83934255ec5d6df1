#include "host/data/calib_text.h"

#include "host/common/error.h"
#include "host/data/text.h"

namespace vkdba::data {

CalibText CalibText::parse(std::string_view text, const std::string& source) {
  CalibText c;
  c.source_ = source;
  for (const Line& l : split_lines(text)) {
    if (trim(l.text).empty()) continue;
    size_t colon = l.text.find(':');
    if (colon == std::string_view::npos)
      fail(source, ":", l.number, ": expected 'KEY: values', found no ':'");
    std::string key(trim(l.text.substr(0, colon)));
    if (key.empty()) fail(source, ":", l.number, ": empty key before ':'");
    for (char ch : key)
      if (ch == ' ' || ch == '\t') fail(source, ":", l.number, ": key '", key, "' contains a space");
    for (const Entry& e : c.entries_)
      if (e.key == key) fail(source, ":", l.number, ": key '", key, "' repeats line ", e.line);
    c.entries_.push_back({key, std::string(trim(l.text.substr(colon + 1))), l.number});
  }
  return c;
}

CalibText CalibText::read(const std::string& path) { return parse(read_text_file(path), path); }

bool CalibText::has(const std::string& key) const {
  for (const Entry& e : entries_)
    if (e.key == key) return true;
  return false;
}

const CalibText::Entry& CalibText::entry(const std::string& key) const {
  for (const Entry& e : entries_)
    if (e.key == key) return e;
  fail(source_, ": key '", key, "' missing");
}

const std::string& CalibText::value(const std::string& key) const { return entry(key).value; }

std::vector<double> CalibText::numbers(const std::string& key, size_t n) const {
  const Entry& e = entry(key);
  auto toks = split_ws(e.value);
  if ((n && toks.size() != n) || toks.empty())
    fail(source_, ":", e.line, ": key '", key, "' has ", toks.size(), " values, expected ",
         n ? std::to_string(n) : std::string("at least 1"));
  std::vector<double> v(toks.size());
  for (size_t i = 0; i < toks.size(); ++i)
    if (!parse_double(toks[i], v[i]))
      fail(source_, ":", e.line, ": key '", key, "' value ", i + 1, " '", std::string(toks[i]),
           "' is not a finite number");
  return v;
}

Eigen::Matrix3d CalibText::mat3(const std::string& key) const {
  auto v = numbers(key, 9);
  Eigen::Matrix3d m;
  for (int i = 0; i < 9; ++i) m(i / 3, i % 3) = v[i];
  return m;
}

Eigen::Vector3d CalibText::vec3(const std::string& key) const {
  auto v = numbers(key, 3);
  return {v[0], v[1], v[2]};
}

Eigen::Vector2d CalibText::vec2(const std::string& key) const {
  auto v = numbers(key, 2);
  return {v[0], v[1]};
}

Eigen::Matrix<double, 3, 4> CalibText::mat34(const std::string& key) const {
  auto v = numbers(key, 12);
  Eigen::Matrix<double, 3, 4> m;
  for (int i = 0; i < 12; ++i) m(i / 4, i % 4) = v[i];
  return m;
}

void CalibText::set(const std::string& key, const std::string& value) {
  for (Entry& e : entries_)
    if (e.key == key) { e.value = value; return; }
  entries_.push_back({key, value, static_cast<int>(entries_.size()) + 1});
}

std::string CalibText::text() const {
  std::string s;
  for (const Entry& e : entries_) s += e.key + ": " + e.value + "\n";
  return s;
}

std::vector<std::string> CalibText::keys() const {
  std::vector<std::string> k;
  for (const Entry& e : entries_) k.push_back(e.key);
  return k;
}

}  // namespace vkdba::data
