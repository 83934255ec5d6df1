#include "host/data/split.h"

#include <cstdio>

#include "host/common/error.h"
#include "host/data/text.h"

namespace vkdba::data {

std::string SplitEntry::id() const {
  char buf[32];
  std::snprintf(buf, sizeof buf, " %010lld %c", static_cast<long long>(frame), side);
  return folder + buf;
}

std::vector<SplitEntry> parse_split(std::string_view text, const std::string& source) {
  std::vector<SplitEntry> out;
  for (const Line& l : split_lines(text)) {
    auto t = split_ws(trim(l.text));
    if (t.empty()) continue;
    if (t.size() != 3)
      fail(source, ":", l.number, ": expected 'folder frame side' (3 fields), found ", t.size());
    SplitEntry e;
    e.folder = std::string(t[0]);
    bool digits = !t[1].empty() && t[1].size() <= 12;
    for (char c : t[1]) digits = digits && c >= '0' && c <= '9';
    if (!digits || !parse_int64(t[1], e.frame))
      fail(source, ":", l.number, ": frame '", std::string(t[1]), "' is not a non-negative integer");
    if (t[2] != "l" && t[2] != "r")
      fail(source, ":", l.number, ": side '", std::string(t[2]), "' is not 'l' or 'r'");
    e.side = t[2][0];
    out.push_back(std::move(e));
  }
  if (out.empty()) fail("split list ", source, " has no entries");
  return out;
}

std::vector<SplitEntry> read_split(const std::string& path) {
  return parse_split(read_text_file(path), path);
}

std::string format_split(const std::vector<SplitEntry>& entries) {
  std::string s;
  for (const SplitEntry& e : entries) s += e.id() + "\n";
  return s;
}

void write_split(const std::string& path, const std::vector<SplitEntry>& entries) {
  write_text_file(path, format_split(entries));
}

}  // namespace vkdba::data
