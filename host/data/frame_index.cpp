#include "host/data/frame_index.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <memory>
#include <set>

#include "host/common/error.h"
#include "host/common/file_io.h"
#include "host/common/progress.h"
#include "host/data/image_io.h"
#include "host/data/intrinsics.h"
#include "host/data/kitti_calib.h"
#include "host/data/kitti_raw.h"
#include "host/data/odometry.h"
#include "host/data/parallel.h"
#include "host/data/split.h"
#include "host/data/text.h"

namespace vkdba::data {

namespace fs = std::filesystem;

namespace {

constexpr const char* kExtensions[] = {".png", ".jpg", ".jpeg"};
constexpr size_t kNamedMissing = 5;  // missing files an error names

// One (folder, side) of the split with the frames its snippets need.
struct Group {
  std::string folder;
  char side = 'l';
  int64_t frames = -1;        // from the timestamps file; -1 where there is none
  std::vector<int64_t> need;  // sorted
  std::vector<int> ext;       // per needed frame: index into kExtensions, -1 missing
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  std::vector<std::pair<int64_t, std::string>> centres;
};

bool odometry(const IndexConfig& c) { return c.format == "odometry"; }

// The folder of a group's images and a frame's file stem.
std::string image_dir(const IndexConfig& c, const Group& g) {
  const int cam = g.side == 'r' ? 3 : 2;
  if (odometry(c))
    return (fs::path(c.root) / "sequences" / odometry_sequence_name(g.folder) / ("image_" + std::to_string(cam))).string();
  return (fs::path(c.root) / g.folder / ("image_0" + std::to_string(cam)) / "data").string();
}
std::string stem(const IndexConfig& c, int64_t frame) { return frame_name(frame, odometry(c) ? 6 : 10); }
std::string frame_path(const IndexConfig& c, const Group& g, size_t i, int ext) {
  return (fs::path(image_dir(c, g)) / (stem(c, g.need[i]) + kExtensions[ext < 0 ? 0 : ext])).string();
}

// Frames of the video from its timestamps (one line a frame), -1 when there is no such file.
int64_t frame_count(const IndexConfig& c, const Group& g) {
  const fs::path t = odometry(c) ? fs::path(c.root) / "sequences" / odometry_sequence_name(g.folder) / "times.txt"
                                 : fs::path(image_dir(c, g)).parent_path() / "timestamps.txt";
  std::error_code ec;
  if (!fs::is_regular_file(t, ec)) return -1;
  int64_t n = 0;
  for (const Line& l : split_lines(read_text_file(t.string()))) n += !trim(l.text).empty();
  return n;
}

uint64_t fnv(const std::string& s, uint64_t h = 1469598103934665603ull) {
  for (unsigned char ch : s) h = (h ^ ch) * 1099511628211ull;
  return (h ^ 0xff) * 1099511628211ull;
}

std::string cache_file(const IndexConfig& c, const std::string& split_text) {
  if (c.cache_dir.empty()) return "";
  std::error_code ec;
  const fs::path root = fs::weakly_canonical(fs::absolute(c.root), ec);
  uint64_t h = fnv("index-v1 " + c.format + " " + root.string() + " " + std::to_string(c.snippet) + " " +
                   std::to_string(c.frame_stride));
  h = fnv(split_text, h);
  char name[40];
  std::snprintf(name, sizeof name, "index_%016llx.txt", static_cast<unsigned long long>(h));
  return (fs::path(c.cache_dir) / name).string();
}

// The cache holds what was found: per group its frame count, K and each needed frame's file
// extension ("-" for none). What to do with a missing frame is decided again on every run.
std::string format_cache(const std::vector<Group>& groups) {
  std::string s;
  for (const Group& g : groups) {
    s += "group " + g.folder + " " + g.side + " " + std::to_string(g.frames);
    for (int e = 0; e < 9; ++e) s += " " + fmt_exact(g.K(e / 3, e % 3));
    s += "\n";
    for (size_t i = 0; i < g.need.size(); ++i)
      s += std::to_string(g.need[i]) + (g.ext[i] < 0 ? "-" : kExtensions[g.ext[i]]) + (i + 1 < g.need.size() ? " " : "\n");
  }
  return s;
}

// Fills the groups (already holding folder, side and need) from the cache; false if it does not fit.
bool read_cache(const std::string& path, std::vector<Group>& groups) {
  std::error_code ec;
  if (path.empty() || !fs::is_regular_file(path, ec)) return false;
  const std::string text = read_text_file(path);
  const auto lines = split_lines(text);
  if (lines.size() != 2 * groups.size()) return false;
  for (size_t gi = 0; gi < groups.size(); ++gi) {
    Group& g = groups[gi];
    const auto head = split_ws(lines[2 * gi].text);
    const auto tok = split_ws(lines[2 * gi + 1].text);
    if (head.size() != 13 || head[0] != "group" || head[1] != g.folder || head[2] != std::string(1, g.side) ||
        !parse_int64(head[3], g.frames) || tok.size() != g.need.size())
      return false;
    for (int e = 0; e < 9; ++e)
      if (!parse_double(head[4 + e], g.K(e / 3, e % 3))) return false;
    g.ext.assign(g.need.size(), -1);
    for (size_t i = 0; i < tok.size(); ++i) {
      const std::string t(tok[i]), n = std::to_string(g.need[i]);
      if (t.compare(0, n.size(), n) != 0) return false;
      const std::string suffix = t.substr(n.size());
      for (int e = 0; e < 3; ++e)
        if (suffix == kExtensions[e]) g.ext[i] = e;
      if (g.ext[i] < 0 && suffix != "-") return false;
    }
  }
  return true;
}

std::vector<Group> group_entries(const std::vector<SplitEntry>& entries, int half, int stride) {
  std::vector<Group> groups;
  std::map<std::pair<std::string, char>, size_t> at;
  std::vector<std::set<int64_t>> need;
  for (const SplitEntry& e : entries) {
    auto [it, fresh] = at.emplace(std::make_pair(e.folder, e.side), groups.size());
    if (fresh) {
      groups.push_back({e.folder, e.side});
      need.emplace_back();
    }
    groups[it->second].centres.push_back({e.frame, e.id()});
    for (int64_t f = e.frame - half; f <= e.frame + half; f += stride)
      if (f >= 0) need[it->second].insert(f);
  }
  for (size_t i = 0; i < groups.size(); ++i) groups[i].need.assign(need[i].begin(), need[i].end());
  return groups;
}

// Which files exist: every needed frame of every group, on a pool, with a progress bar.
void resolve_files(const IndexConfig& c, std::vector<Group>& groups) {
  std::vector<std::pair<size_t, size_t>> items;
  for (size_t g = 0; g < groups.size(); ++g) {
    groups[g].frames = frame_count(c, groups[g]);
    groups[g].ext.assign(groups[g].need.size(), -1);
    for (size_t i = 0; i < groups[g].need.size(); ++i) items.push_back({g, i});
  }
  std::unique_ptr<Progress> bar;
  if (c.progress) bar = std::make_unique<Progress>("index " + fs::path(c.split_file).filename().string(),
                                                   static_cast<int64_t>(items.size()), 0, "files");
  parallel_for(
      static_cast<int64_t>(items.size()), std::max(1, c.threads),
      [&](int64_t k) {
        auto [g, i] = items[static_cast<size_t>(k)];
        Group& gr = groups[g];
        if (gr.frames >= 0 && gr.need[i] >= gr.frames) return;  // past the end: never there
        std::error_code ec;
        for (int e = 0; e < 3; ++e)
          if (fs::is_regular_file(frame_path(c, gr, i, e), ec)) {
            gr.ext[i] = e;
            return;
          }
      },
      [&](int64_t done) {
        if (bar) bar->update(done);
      });
  if (bar) bar->finish();
  // K at each video's own image size: the date's (or sequence's) calibration, scaled from the
  // calibrated size to the files' (images may have been converted to another size).
  std::map<std::string, KittiCalib> calibs;
  for (Group& g : groups) {
    const auto first = std::find_if(g.ext.begin(), g.ext.end(), [](int e) { return e >= 0; });
    if (first == g.ext.end()) continue;
    const cv::Size sz = image_size(frame_path(c, g, static_cast<size_t>(first - g.ext.begin()), *first));
    const int cam = g.side == 'r' ? 3 : 2;
    if (odometry(c)) {
      const OdometryCalib oc = read_odometry_calib((fs::path(image_dir(c, g)).parent_path() / "calib.txt").string());
      g.K = oc.P[static_cast<size_t>(cam)].block<3, 3>(0, 0);
      continue;
    }
    const std::string date = (fs::path(c.root) / g.folder).parent_path().string();
    if (!calibs.count(date)) calibs.emplace(date, read_kitti_calib(date));
    const KittiCalib& k = calibs.at(date);
    g.K = scale_intrinsics(k.K_rect(cam), sz.width / static_cast<double>(k.width(cam)),
                           sz.height / static_cast<double>(k.height(cam)));
  }
}

// The group's video with the entries whose snippets are whole; the others are counted in out
// (past an end, or missing a frame: its files added to out.missing once).
IndexClip make_clip(const IndexConfig& c, const Group& g, FrameIndex& out, std::set<std::string>& missing) {
  const int half = c.snippet / 2 * c.frame_stride;
  IndexClip clip;
  clip.name = g.folder;
  clip.side = g.side;
  clip.K = g.K;
  if (!g.need.empty()) {
    clip.first_frame = g.need.front();
    clip.paths.resize(static_cast<size_t>(g.need.back() - g.need.front() + 1));
  }
  std::map<int64_t, size_t> at;
  for (size_t i = 0; i < g.need.size(); ++i) at[g.need[i]] = i;
  for (const auto& [frame, id] : g.centres) {
    std::vector<std::string> gone;
    bool outside = false;
    for (int64_t f = frame - half; f <= frame + half; f += c.frame_stride) {
      if (f < 0 || (g.frames >= 0 && f >= g.frames)) {
        // A centre past the end is a missing frame; a neighbour there drops the entry.
        if (f == frame) gone.push_back(frame_path(c, g, at.at(f), 0) + " (past the video's end)");
        outside = true;
        continue;
      }
      const size_t i = at.at(f);
      if (g.ext[i] < 0) gone.push_back(frame_path(c, g, i, 0) + " (or .jpg)");
      else clip.paths[static_cast<size_t>(f - clip.first_frame)] = frame_path(c, g, i, g.ext[i]);
    }
    if (!gone.empty()) {
      ++out.skipped;
      for (auto& p : gone)
        if (missing.insert(p).second) out.missing.push_back(p);
    } else if (outside) {
      ++out.past_end;
    } else {
      clip.centres.push_back({frame, id});
    }
  }
  return clip;
}

}  // namespace

std::string odometry_sequence_name(const std::string& folder) {
  int64_t n = 0;
  if (folder.size() <= 2 && parse_int64(folder, n) && n >= 0) return (n < 10 ? "0" : "") + std::to_string(n);
  return folder;
}

FrameIndex build_frame_index(const IndexConfig& c) {
  VKDBA_CHECK(c.format == "kitti_raw" || c.format == "odometry", "frame index: unknown format '", c.format, "'");
  VKDBA_CHECK(c.snippet >= 1 && c.snippet % 2 == 1 && c.frame_stride >= 1, "frame index: snippet ", c.snippet,
              " must be odd and frame_stride ", c.frame_stride, " positive");
  const std::string text = read_text_file(c.split_file);
  const std::vector<SplitEntry> entries = parse_split(text, c.split_file);
  const int half = c.snippet / 2 * c.frame_stride;
  std::vector<Group> groups = group_entries(entries, half, c.frame_stride);
  FrameIndex out;
  out.entries = entries.size();
  out.cache_file = cache_file(c, text);
  bool cached = false;
  try {
    cached = read_cache(out.cache_file, groups);
  } catch (const Error&) {
    cached = false;  // unreadable: resolve again
  }
  // A cache that recorded missing frames is not trusted: they may have been downloaded since.
  for (const Group& g : groups)
    for (size_t i = 0; cached && i < g.need.size(); ++i)
      cached = g.ext[i] >= 0 || (g.frames >= 0 && g.need[i] >= g.frames);
  if (!cached) {
    resolve_files(c, groups);
    if (!out.cache_file.empty()) {
      make_dirs(c.cache_dir);
      io::write_file_atomic(out.cache_file, format_cache(groups));
    }
  }
  out.from_cache = cached;
  std::set<std::string> missing;
  std::vector<std::string> absent;  // video folders not there at all (a drive not downloaded)
  for (const Group& g : groups) {
    std::error_code ec;
    if (std::none_of(g.ext.begin(), g.ext.end(), [](int e) { return e >= 0; }) && !fs::is_directory(image_dir(c, g), ec))
      absent.push_back(image_dir(c, g));
    IndexClip clip = make_clip(c, g, out, missing);
    if (!clip.centres.empty()) out.clips.push_back(std::move(clip));
  }
  if (!out.missing.empty() && !c.skip_missing) {
    std::string named;
    for (size_t i = 0; i < std::min(out.missing.size(), kNamedMissing); ++i) named += "\n  " + out.missing[i];
    if (!absent.empty())
      named += "\n" + std::to_string(absent.size()) + " of " + std::to_string(groups.size()) +
               " video folders do not exist, the first: " + absent.front();
    fail("split ", c.split_file, ": ", out.missing.size(), " missing frame", out.missing.size() == 1 ? "" : "s", " (",
         out.skipped, " of ", out.entries, " entries need them), the first:", named,
         c.mention_skip ? "\n(--skip-missing trains on the other entries)" : "");
  }
  if (out.clips.empty())
    fail("split ", c.split_file, ": no entry of ", out.entries, " has all its frames under ", c.root, " (", out.skipped,
         " miss a frame, ", out.past_end, " have neighbours outside their video)");
  return out;
}

}  // namespace vkdba::data
