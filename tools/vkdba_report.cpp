// vkdba_report: turns a training run folder into report.md + report.html with pictures.
//
//   vkdba_report RUN_DIR [--out DIR] [--log FILE] [--eval FILE] [--pictures DIR]
//                [--gt-traj FILE] [--pred-traj FILE] [--title TEXT] [--max-frames N] [--smooth N]
//
// Defaults follow the run folder convention of host/eval/report.h: RUN_DIR/log.jsonl (else the
// first *.jsonl), RUN_DIR/eval.json, RUN_DIR/pictures/<name>_{input,gt,pred}.*, trajectories
// RUN_DIR/traj_{gt,pred}.txt (else <seq>_{gt,pred}_kitti.txt), output RUN_DIR/report.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "host/common/error.h"
#include "host/eval/report.h"

namespace fs = std::filesystem;
using namespace vkdba;

namespace {

void usage() {
  std::fprintf(stderr,
               "usage: vkdba_report RUN_DIR [--out DIR] [--log FILE] [--eval FILE] [--pictures DIR]\n"
               "                    [--gt-traj FILE] [--pred-traj FILE] [--title TEXT]\n"
               "                    [--max-frames N] [--smooth N]\n");
}

std::string first_with_suffix(const fs::path& dir, const std::string& suffix) {
  std::vector<std::string> hits;
  if (!fs::is_directory(dir)) return {};
  for (const auto& e : fs::directory_iterator(dir)) {
    std::string n = e.path().filename().string();
    if (e.is_regular_file() && n.size() > suffix.size() && n.compare(n.size() - suffix.size(), suffix.size(), suffix) == 0)
      hits.push_back(e.path().string());
  }
  std::sort(hits.begin(), hits.end());
  return hits.empty() ? std::string() : hits.front();
}

// pictures/<name>_input.*, <name>_gt.*, <name>_pred.* grouped by name, sorted.
std::vector<eval::ReportFrame> find_frames(const fs::path& dir, int max_frames) {
  std::map<std::string, eval::ReportFrame> by_name;
  if (!fs::is_directory(dir)) return {};
  for (const auto& e : fs::directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    std::string stem = e.path().stem().string(), path = e.path().string();
    for (const char* role : {"_input", "_gt", "_pred"}) {
      std::string r(role);
      if (stem.size() <= r.size() || stem.compare(stem.size() - r.size(), r.size(), r) != 0) continue;
      std::string name = stem.substr(0, stem.size() - r.size());
      eval::ReportFrame& f = by_name[name];
      f.name = name;
      (r == "_input" ? f.input_path : r == "_gt" ? f.gt_path : f.pred_path) = path;
    }
  }
  std::vector<eval::ReportFrame> out;
  for (auto& [name, f] : by_name) {
    if (f.input_path.empty() || f.pred_path.empty()) {
      std::fprintf(stderr, "vkdba_report: skipping picture '%s' (needs _input and _pred)\n", name.c_str());
      continue;
    }
    if (max_frames >= 0 && static_cast<int>(out.size()) >= max_frames) break;
    out.push_back(f);
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string run, out, log, ev, pictures, gt_traj, pred_traj, title;
    int max_frames = 4, smooth = 0;
    for (int i = 1; i < argc; ++i) {
      std::string a = argv[i];
      auto value = [&]() -> std::string {
        VKDBA_CHECK(i + 1 < argc, "option ", a, " needs a value");
        return argv[++i];
      };
      if (a == "-h" || a == "--help") {
        usage();
        return 0;
      } else if (a == "--out") out = value();
      else if (a == "--log") log = value();
      else if (a == "--eval") ev = value();
      else if (a == "--pictures") pictures = value();
      else if (a == "--gt-traj") gt_traj = value();
      else if (a == "--pred-traj") pred_traj = value();
      else if (a == "--title") title = value();
      else if (a == "--max-frames") max_frames = std::stoi(value());
      else if (a == "--smooth") smooth = std::stoi(value());
      else if (!a.empty() && a[0] == '-') fail("unknown option ", a);
      else {
        VKDBA_CHECK(run.empty(), "more than one run folder given (", run, ", ", a, ")");
        run = a;
      }
    }
    if (run.empty()) {
      usage();
      return 2;
    }
    VKDBA_CHECK(fs::is_directory(run), "run folder ", run, " does not exist");
    const fs::path r(run);
    eval::ReportInputs in;
    in.run_dir = run;
    in.title = title.empty() ? "vkdba run " + r.filename().string() : title;
    in.smooth = smooth;
    in.log_path = !log.empty() ? log : fs::exists(r / "log.jsonl") ? (r / "log.jsonl").string()
                                                                    : first_with_suffix(r, ".jsonl");
    in.eval_path = !ev.empty() ? ev : fs::exists(r / "eval.json") ? (r / "eval.json").string() : "";
    in.frames = find_frames(pictures.empty() ? r / "pictures" : fs::path(pictures), max_frames);
    in.gt_trajectory_path = !gt_traj.empty() ? gt_traj
                            : fs::exists(r / "traj_gt.txt") ? (r / "traj_gt.txt").string()
                                                            : first_with_suffix(r, "_gt_kitti.txt");
    in.pred_trajectory_path = !pred_traj.empty() ? pred_traj
                              : fs::exists(r / "traj_pred.txt") ? (r / "traj_pred.txt").string()
                                                                : first_with_suffix(r, "_pred_kitti.txt");
    if (in.log_path.empty() && in.eval_path.empty() && in.frames.empty() &&
        in.gt_trajectory_path.empty() && in.pred_trajectory_path.empty())
      fail("run folder ", run, " has nothing to report (no log.jsonl, eval.json, pictures/ or trajectories)");
    eval::ReportOutputs res = eval::write_report(in, out.empty() ? (r / "report").string() : out);
    std::printf("%s\n%s\n", res.markdown.c_str(), res.html.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vkdba_report: %s\n", e.what());
    return 1;
  }
}
