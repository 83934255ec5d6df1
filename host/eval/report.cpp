#include "host/eval/report.h"

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "host/common/error.h"
#include "host/common/file_io.h"
#include "host/eval/depth_io.h"
#include "host/eval/plot.h"

namespace vkdba::eval {
namespace fs = std::filesystem;

std::vector<nlohmann::json> read_json_lines(const std::string& path) {
  std::ifstream f(path);
  VKDBA_CHECK(f, "cannot open log ", path);
  std::vector<nlohmann::json> rows;
  std::string line;
  int ln = 0;
  while (std::getline(f, line)) {
    ++ln;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    try {
      rows.push_back(nlohmann::json::parse(line));
    } catch (const nlohmann::json::exception& e) {
      fail(path, ":", ln, ": not a JSON object: ", e.what());
    }
    VKDBA_CHECK(rows.back().is_object(), path, ":", ln, ": expected a JSON object per line");
  }
  return rows;
}

cv::Mat load_picture(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  if (ext == ".npy") return read_npy(path);
  cv::Mat m = cv::imread(path, cv::IMREAD_UNCHANGED);
  VKDBA_CHECK(!m.empty(), "cannot read picture ", path);
  if (m.type() == CV_16UC1) {
    cv::Mat d;
    m.convertTo(d, CV_32F, 1.0 / kDepthPngScale);
    return d;
  }
  if (m.depth() == CV_16U) m.convertTo(m, CV_8U, 1.0 / 257);
  return m;
}

void write_eval_json(const std::string& path, const nlohmann::json& j) { io::write_file_atomic(path, j.dump(2) + "\n"); }

nlohmann::json eval_json(const DepthEvalResult* depth, const std::vector<OdometryEvalResult>& pose) {
  nlohmann::json j = nlohmann::json::object();
  if (depth) j["depth"] = to_json(*depth);
  if (!pose.empty()) {
    j["pose"] = nlohmann::json::object();
    for (const auto& p : pose) j["pose"][p.sequence] = to_json(p);
  }
  return j;
}

namespace {

std::string html_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    switch (c) {
      case '&': o += "&amp;"; break;
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '"': o += "&quot;"; break;
      default: o += c;
    }
  }
  return o;
}

std::string num(double v, const char* f = "%.4g") {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

// A table kept as cells, rendered to Markdown and HTML alike.
struct Table {
  std::vector<std::string> head;
  std::vector<std::vector<std::string>> rows;
  std::string md() const {
    std::ostringstream o;
    o << '|';
    for (const auto& h : head) o << ' ' << h << " |";
    o << "\n|";
    for (size_t i = 0; i < head.size(); ++i) o << (i == 0 ? "---|" : "---:|");
    o << '\n';
    for (const auto& r : rows) {
      o << '|';
      for (const auto& c : r) o << ' ' << c << " |";
      o << '\n';
    }
    return o.str();
  }
  std::string html() const {
    std::ostringstream o;
    o << "<table>\n<tr>";
    for (const auto& h : head) o << "<th>" << html_escape(h) << "</th>";
    o << "</tr>\n";
    for (const auto& r : rows) {
      o << "<tr>";
      for (const auto& c : r) o << "<td>" << html_escape(c) << "</td>";
      o << "</tr>\n";
    }
    o << "</table>\n";
    return o.str();
  }
};

// The page is built once as a list of blocks, then written in both formats.
struct Page {
  std::ostringstream md, html;
  void heading(const std::string& s, int level = 2) {
    md << std::string(level, '#') << ' ' << s << "\n\n";
    html << "<h" << level << '>' << html_escape(s) << "</h" << level << ">\n";
  }
  void para(const std::string& s) {
    md << s << "\n\n";
    html << "<p>" << html_escape(s) << "</p>\n";
  }
  void table(const Table& t) {
    md << t.md() << '\n';
    html << t.html();
  }
  void picture(const std::string& file, const std::string& alt) {
    md << "![" << alt << "](" << file << ")\n\n";
    html << "<p><img src=\"" << html_escape(file) << "\" alt=\"" << html_escape(alt) << "\"></p>\n";
  }
  void code(const std::string& s) {
    md << "```\n" << s << "\n```\n\n";
    html << "<pre>" << html_escape(s) << "</pre>\n";
  }
};

void write_picture(const std::string& path, const cv::Mat& img) { write_image(path, img); }

void write_text(const std::string& path, const std::string& text) { io::write_file_atomic(path, text); }

// Numeric keys of the log in order of first appearance, without the x axis.
std::vector<std::string> numeric_keys(const std::vector<nlohmann::json>& log) {
  std::vector<std::string> keys;
  std::set<std::string> seen;
  for (const auto& row : log)
    for (auto it = row.begin(); it != row.end(); ++it)
      if (it.value().is_number() && it.key() != "step" && it.key() != "epoch" && seen.insert(it.key()).second)
        keys.push_back(it.key());
  return keys;
}

Series series_of(const std::vector<nlohmann::json>& log, const std::string& key) {
  Series s;
  s.name = key;
  for (size_t i = 0; i < log.size(); ++i) {
    const auto& row = log[i];
    if (!row.contains(key) || !row[key].is_number()) continue;
    double x = row.contains("step") && row["step"].is_number() ? row["step"].get<double>() : double(i);
    s.x.push_back(x);
    s.y.push_back(row[key].get<double>());
  }
  return s;
}

bool wants_log_scale(const std::vector<Series>& ss) {
  double lo = INFINITY, hi = 0;
  for (const auto& s : ss)
    for (double v : s.y) {
      if (!std::isfinite(v)) continue;
      if (v <= 0) return false;
      lo = std::min(lo, v), hi = std::max(hi, v);
    }
  return std::isfinite(lo) && hi / lo > 20;
}

void add_log_section(Page& page, const std::vector<nlohmann::json>& log, int smooth_opt,
                     const std::string& out, ReportOutputs& res) {
  page.heading("Training curves");
  std::vector<std::string> keys = numeric_keys(log);
  if (keys.empty()) {
    page.para("The log holds no numeric values.");
    return;
  }
  std::vector<Series> losses, others;
  for (const auto& k : keys) (k.find("loss") != std::string::npos ? losses : others).push_back(series_of(log, k));
  if (losses.empty()) std::swap(losses, others);  // plot whatever there is
  size_t n = 0;
  for (const auto& s : losses) n = std::max(n, s.y.size());
  PlotOptions o;
  o.title = "Losses";
  o.xlabel = log.front().contains("step") ? "step" : "log row";
  o.ylabel = "value";
  o.log_y = wants_log_scale(losses);
  o.smooth = smooth_opt > 0 ? smooth_opt : std::max<int>(1, static_cast<int>(n / 50));
  write_picture((fs::path(out) / "loss.png").string(), plot_lines(losses, o));
  res.pictures.push_back((fs::path(out) / "loss.png").string());
  page.picture("loss.png", "loss curves");
  // Every other series in one grid of small plots, four a row.
  if (!others.empty()) {
    std::vector<std::vector<cv::Mat>> rows;
    for (size_t i = 0; i < others.size(); ++i) {
      PlotOptions so = o;
      so.title = others[i].name;
      so.ylabel = others[i].name;
      so.height = 300;
      so.log_y = wants_log_scale({others[i]});
      if (i % 4 == 0) rows.emplace_back();
      rows.back().push_back(plot_lines({others[i]}, so));
    }
    write_picture((fs::path(out) / "curves.png").string(), picture_grid(rows, {}, 400));
    res.pictures.push_back((fs::path(out) / "curves.png").string());
    page.picture("curves.png", "the other logged values");
  }
  // Last and best value of each series.
  Table t;
  t.head = {"key", "last", "min", "max", "points"};
  for (const auto& k : keys) {
    Series s = series_of(log, k);
    if (s.y.empty()) continue;
    t.rows.push_back({k, num(s.y.back()), num(*std::min_element(s.y.begin(), s.y.end())),
                      num(*std::max_element(s.y.begin(), s.y.end())), std::to_string(s.y.size())});
  }
  page.table(t);
}

void add_depth_table(Page& page, const nlohmann::json& d) {
  page.heading("Depth (Eigen protocol)");
  if (!d.contains("metrics") || !d["metrics"].is_object()) {
    page.code(d.dump(2));
    return;
  }
  DepthMetrics m = depth_metrics_from_json(d["metrics"]);
  Table t;
  for (int k = 0; k < DepthMetrics::kCount; ++k) t.head.push_back(DepthMetrics::name(k));
  t.rows.emplace_back();
  for (int k = 0; k < DepthMetrics::kCount; ++k) t.rows.back().push_back(num(m.get(k), "%.3f"));
  page.table(t);
  std::ostringstream s;
  if (d.contains("num_images")) s << d["num_images"].get<int64_t>() << " images";
  if (d.contains("options")) {
    const auto& o = d["options"];
    if (o.contains("max_depth")) s << ", depth cap " << num(o["max_depth"].get<double>()) << " m";
    if (o.value("garg_crop", false)) s << ", Garg crop";
    if (o.value("median_scaling", false) && d.contains("scale"))
      s << ", median scaling (ratio median " << num(d["scale"].value("median", 0.0), "%.3f")
        << ", std " << num(d["scale"].value("std_rel", 0.0), "%.3f") << " relative)";
  }
  if (!s.str().empty()) page.para(s.str() + ".");
}

void add_pose_table(Page& page, const nlohmann::json& p) {
  page.heading("Pose (5-frame ATE)");
  Table t;
  t.head = {"sequence", "ATE mean", "ATE std", "snippets"};
  auto row = [&](const std::string& name, const nlohmann::json& r) {
    t.rows.push_back({name, num(r.value("ate_mean", NAN), "%.4f"), num(r.value("ate_std", NAN), "%.4f"),
                      std::to_string(r.value("num_snippets", 0))});
  };
  if (p.contains("ate_mean")) row(p.value("sequence", "-"), p);
  else
    for (auto it = p.begin(); it != p.end(); ++it)
      if (it.value().is_object()) row(it.key(), it.value());
  if (t.rows.empty()) page.code(p.dump(2));
  else page.table(t);
}

void add_eval_section(Page& page, const nlohmann::json& e) {
  bool shown = false;
  if (e.contains("depth")) add_depth_table(page, e["depth"]), shown = true;
  else if (e.contains("metrics")) add_depth_table(page, e), shown = true;
  if (e.contains("pose")) add_pose_table(page, e["pose"]), shown = true;
  else if (e.contains("ate_mean")) add_pose_table(page, e), shown = true;
  if (!shown) {
    page.heading("Evaluation");
    page.code(e.dump(2));
  }
}

cv::Mat frame_picture(const cv::Mat& m, const std::string& path) {
  if (!m.empty()) return m;
  if (!path.empty()) return load_picture(path);
  return {};
}

}  // namespace

ReportOutputs write_report(const ReportInputs& in, const std::string& out_dir) {
  fs::create_directories(out_dir);
  ReportOutputs res;
  Page page;
  page.heading(in.title, 1);
  if (!in.run_dir.empty()) page.para("Run: " + in.run_dir);

  nlohmann::json ev = in.eval;
  if (ev.is_null() && !in.eval_path.empty()) {
    std::ifstream f(in.eval_path);
    VKDBA_CHECK(f, "cannot open evaluation file ", in.eval_path);
    try {
      ev = nlohmann::json::parse(f);
    } catch (const nlohmann::json::exception& e) {
      fail("evaluation file ", in.eval_path, " is not JSON: ", e.what());
    }
  }
  if (!ev.is_null()) add_eval_section(page, ev);

  if (!in.frames.empty()) {
    std::vector<std::vector<cv::Mat>> rows;
    std::vector<std::string> names;
    bool any_gt = false;
    for (const auto& f : in.frames) any_gt |= !f.gt.empty() || !f.gt_path.empty();
    for (const auto& f : in.frames) {
      cv::Mat a = frame_picture(f.input, f.input_path), g = frame_picture(f.gt, f.gt_path),
              p = frame_picture(f.pred, f.pred_path);
      VKDBA_CHECK(!a.empty() && !p.empty(), "report frame '", f.name, "' needs an input and a prediction");
      std::vector<cv::Mat> r = {a};
      if (any_gt) r.push_back(g.empty() ? cv::Mat(a.size(), CV_8UC3, cv::Scalar(255, 255, 255)) : g);
      r.push_back(p);
      rows.push_back(r);
      names.push_back(f.name);
    }
    std::vector<std::string> titles = {"input"};
    if (any_gt) titles.push_back("ground truth");
    titles.push_back("prediction");
    page.heading("Test frames");
    write_picture((fs::path(out_dir) / "frames.png").string(), picture_grid(rows, titles, 400));
    res.pictures.push_back((fs::path(out_dir) / "frames.png").string());
    page.picture("frames.png", "input, ground truth and prediction");
    std::string list;
    for (size_t i = 0; i < names.size(); ++i) list += (i ? ", " : "") + names[i];
    page.para("Rows, top to bottom: " + list + ". Depth is shown as disparity (near is light).");
  }

  PoseList gt = in.gt_trajectory, pred = in.pred_trajectory;
  if (gt.empty() && !in.gt_trajectory_path.empty()) gt = read_kitti_trajectory(in.gt_trajectory_path);
  if (pred.empty() && !in.pred_trajectory_path.empty()) pred = read_kitti_trajectory(in.pred_trajectory_path);
  if (!gt.empty() || !pred.empty()) {
    std::vector<PoseList> trajs;
    std::vector<std::string> names;
    std::string note;
    if (!gt.empty()) trajs.push_back(relative_to_first(gt)), names.push_back("ground truth");
    if (!pred.empty()) {
      PoseList p = relative_to_first(pred);
      if (in.align_trajectory_scale && gt.size() == pred.size()) {
        double s = alignment_scale(gt, pred);
        for (auto& m : p) m.block<3, 1>(0, 3) *= s;
        note = "The prediction is scaled by " + num(s, "%.4g") +
               " (least squares on positions; monocular poses have no metric scale).";
      }
      trajs.push_back(p);
      names.push_back("prediction");
    }
    PlotOptions o;
    o.title = "Trajectory seen from above";
    o.width = 700;
    o.height = 700;
    page.heading("Trajectory");
    write_picture((fs::path(out_dir) / "trajectory.png").string(), plot_trajectories_top(trajs, names, o));
    res.pictures.push_back((fs::path(out_dir) / "trajectory.png").string());
    page.picture("trajectory.png", "trajectory, top view");
    if (!note.empty()) page.para(note);
  }

  // The results and pictures first, the training curves after them.
  std::vector<nlohmann::json> log = in.log;
  if (log.empty() && !in.log_path.empty()) log = read_json_lines(in.log_path);
  if (!log.empty()) add_log_section(page, log, in.smooth, out_dir, res);

  res.markdown = (fs::path(out_dir) / "report.md").string();
  res.html = (fs::path(out_dir) / "report.html").string();
  write_text(res.markdown, page.md.str());
  std::ostringstream h;
  h << "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>" << html_escape(in.title)
    << "</title>\n<style>body{font-family:sans-serif;max-width:1300px;margin:2em auto;padding:0 1em}"
       "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 10px;"
       "text-align:right}th{background:#f2f2f2}td:first-child{text-align:left}"
       "img{max-width:100%}pre{background:#f6f6f6;padding:1em;overflow:auto}</style>\n"
       "</head><body>\n"
    << page.html.str() << "</body></html>\n";
  write_text(res.html, h.str());
  return res;
}

}  // namespace vkdba::eval
