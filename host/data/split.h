#pragma once
// Split lists: one "date/drive frame side" line per image, as the Eigen split and Monodepth2's
// lists write them: "2011_09_26/2011_09_26_drive_0002_sync 0000000069 l". The frame may be
// zero-padded or not; side is l (image_02) or r (image_03).
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace vkdba::data {

struct SplitEntry {
  std::string folder;  // "2011_09_26/2011_09_26_drive_0002_sync", relative to the dataset root
  int64_t frame = 0;
  char side = 'l';     // 'l' or 'r'
  int cam() const { return side == 'r' ? 3 : 2; }
  std::string id() const;  // "folder 0000000069 l" (frame padded to 10 digits)
  bool operator==(const SplitEntry& o) const { return folder == o.folder && frame == o.frame && side == o.side; }
};

// Blank lines are skipped; anything else that is not three tokens "folder frame side" is an
// error naming source and line. A list without entries is an error naming source.
std::vector<SplitEntry> parse_split(std::string_view text, const std::string& source);
std::vector<SplitEntry> read_split(const std::string& path);
std::string format_split(const std::vector<SplitEntry>& entries);
void write_split(const std::string& path, const std::vector<SplitEntry>& entries);

}  // namespace vkdba::data
