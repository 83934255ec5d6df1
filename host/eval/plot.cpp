#include "host/eval/plot.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "host/common/error.h"
#include "host/eval/colormap.h"

namespace vkdba::eval {
namespace {

const cv::Scalar kBlack(0, 0, 0), kGrid(225, 225, 225), kWhite(255, 255, 255);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

// A qualitative palette (BGR): blue, orange, green, red, purple, brown, pink, grey, olive, cyan.
const cv::Scalar kPalette[] = {{180, 110, 30}, {20, 130, 250}, {50, 160, 40}, {40, 40, 210},
                               {180, 100, 150}, {70, 90, 140}, {190, 120, 230}, {120, 120, 120},
                               {40, 170, 180}, {200, 190, 30}};
cv::Scalar palette(size_t i) { return kPalette[i % (sizeof kPalette / sizeof kPalette[0])]; }

void text(cv::Mat& img, const std::string& s, cv::Point org, double scale, const cv::Scalar& c,
          int thick = 1) {
  cv::putText(img, s, org, kFont, scale, c, thick, cv::LINE_AA);
}
cv::Size text_size(const std::string& s, double scale, int thick = 1) {
  int base = 0;
  return cv::getTextSize(s, kFont, scale, thick, &base);
}

// Text rotated 90 degrees counter-clockwise, centred vertically at (x, cy).
void vertical_text(cv::Mat& img, const std::string& s, int x, int cy, double scale) {
  cv::Size ts = text_size(s, scale);
  cv::Mat t(ts.height + 8, ts.width + 4, CV_8UC3, kWhite);
  text(t, s, cv::Point(2, ts.height + 2), scale, kBlack);
  cv::Mat r;
  cv::rotate(t, r, cv::ROTATE_90_COUNTERCLOCKWISE);
  int y0 = std::clamp(cy - r.rows / 2, 0, std::max(0, img.rows - r.rows));
  int x0 = std::clamp(x, 0, std::max(0, img.cols - r.cols));
  cv::Rect roi(x0, y0, std::min(r.cols, img.cols - x0), std::min(r.rows, img.rows - y0));
  r(cv::Rect(0, 0, roi.width, roi.height)).copyTo(img(roi));
}

std::vector<double> moving_average(const std::vector<double>& y, int w) {
  std::vector<double> out(y.size(), std::numeric_limits<double>::quiet_NaN());
  double sum = 0;
  int n = 0;
  for (size_t i = 0; i < y.size(); ++i) {
    if (std::isfinite(y[i])) sum += y[i], ++n;
    if (i >= static_cast<size_t>(w) && std::isfinite(y[i - w])) sum -= y[i - w], --n;
    if (n > 0) out[i] = sum / n;
  }
  return out;
}

struct Axes {
  cv::Rect area;
  double x0, x1, y0, y1;
  bool log_y;
  cv::Point2d map(double x, double y) const {
    double yy = log_y ? std::log10(y) : y;
    return {area.x + (x - x0) / (x1 - x0) * area.width,
            area.y + area.height - (yy - y0) / (y1 - y0) * area.height};
  }
};

void draw_frame(cv::Mat& img, const Axes& ax, const PlotOptions& o) {
  const double xspan = ax.x1 - ax.x0;
  std::vector<double> xt = nice_ticks(ax.x0, ax.x1);
  double xstep = xt.size() > 1 ? xt[1] - xt[0] : xspan;
  for (double t : xt) {
    int px = static_cast<int>(std::lround(ax.area.x + (t - ax.x0) / xspan * ax.area.width));
    cv::line(img, {px, ax.area.y}, {px, ax.area.y + ax.area.height}, kGrid, 1);
    cv::line(img, {px, ax.area.y + ax.area.height}, {px, ax.area.y + ax.area.height + 5}, kBlack, 1);
    std::string s = tick_label(t, xstep);
    cv::Size ts = text_size(s, 0.42);
    text(img, s, {px - ts.width / 2, ax.area.y + ax.area.height + 8 + ts.height}, 0.42, kBlack);
  }
  std::vector<double> yt;
  double ystep = 0;
  if (ax.log_y) {
    // Decades, plus 2x and 5x marks when the range spans few of them.
    const bool fine = ax.y1 - ax.y0 < 2.5;
    for (double e = std::floor(ax.y0); e <= ax.y1 + 1e-9; e += 1)
      for (double m : {1.0, 2.0, 5.0}) {
        if (m != 1.0 && !fine) continue;
        double t = e + std::log10(m);
        if (t >= ax.y0 - 1e-9 && t <= ax.y1 + 1e-9) yt.push_back(t);
      }
    if (yt.size() < 2) yt = nice_ticks(ax.y0, ax.y1, 4);  // a tiny range: linear in log space
  } else {
    yt = nice_ticks(ax.y0, ax.y1);
  }
  ystep = yt.size() > 1 ? yt[1] - yt[0] : ax.y1 - ax.y0;
  for (double t : yt) {
    int py = static_cast<int>(std::lround(ax.area.y + ax.area.height -
                                          (t - ax.y0) / (ax.y1 - ax.y0) * ax.area.height));
    cv::line(img, {ax.area.x, py}, {ax.area.x + ax.area.width, py}, kGrid, 1);
    cv::line(img, {ax.area.x - 5, py}, {ax.area.x, py}, kBlack, 1);
    double v = ax.log_y ? std::pow(10.0, t) : t;
    std::string s = ax.log_y ? tick_label(v, std::pow(10.0, std::floor(t + 1e-9))) : tick_label(t, ystep);
    cv::Size ts = text_size(s, 0.42);
    text(img, s, {ax.area.x - 9 - ts.width, py + ts.height / 2}, 0.42, kBlack);
  }
  cv::rectangle(img, ax.area, kBlack, 1);
  if (!o.title.empty()) {
    cv::Size ts = text_size(o.title, 0.6, 1);
    text(img, o.title, {ax.area.x + (ax.area.width - ts.width) / 2, ax.area.y - 14}, 0.6, kBlack, 1);
  }
  if (!o.xlabel.empty()) {
    cv::Size ts = text_size(o.xlabel, 0.5);
    text(img, o.xlabel, {ax.area.x + (ax.area.width - ts.width) / 2, img.rows - 10}, 0.5, kBlack);
  }
  if (!o.ylabel.empty()) vertical_text(img, o.ylabel, 6, ax.area.y + ax.area.height / 2, 0.5);
}

void draw_legend(cv::Mat& img, const Axes& ax, const std::vector<std::string>& names) {
  if (names.empty()) return;
  int w = 0;
  for (const auto& n : names) w = std::max(w, text_size(n, 0.45).width);
  int lh = 20, bw = w + 44, bh = lh * static_cast<int>(names.size()) + 8;
  cv::Rect box(ax.area.x + ax.area.width - bw - 8, ax.area.y + 8, bw, bh);
  cv::rectangle(img, box, kWhite, cv::FILLED);
  cv::rectangle(img, box, cv::Scalar(160, 160, 160), 1);
  for (size_t i = 0; i < names.size(); ++i) {
    int y = box.y + 4 + lh * static_cast<int>(i) + lh / 2;
    cv::line(img, {box.x + 6, y}, {box.x + 30, y}, palette(i), 2, cv::LINE_AA);
    text(img, names[i], {box.x + 36, y + 5}, 0.45, kBlack);
  }
}

void draw_polyline(cv::Mat& img, const Axes& ax, const std::vector<double>& x,
                   const std::vector<double>& y, const cv::Scalar& c, int thick) {
  std::vector<cv::Point> run;
  auto flush = [&] {
    if (run.size() == 1) cv::circle(img, run[0], thick + 1, c, cv::FILLED, cv::LINE_AA);
    if (run.size() > 1) cv::polylines(img, run, false, c, thick, cv::LINE_AA);
    run.clear();
  };
  for (size_t i = 0; i < x.size() && i < y.size(); ++i) {
    bool ok = std::isfinite(x[i]) && std::isfinite(y[i]) && (!ax.log_y || y[i] > 0);
    if (!ok) {
      flush();
      continue;
    }
    cv::Point2d p = ax.map(x[i], y[i]);
    run.emplace_back(static_cast<int>(std::lround(p.x)), static_cast<int>(std::lround(p.y)));
  }
  flush();
}

cv::Scalar faint(const cv::Scalar& c) { return 0.3 * c + 0.7 * kWhite; }

}  // namespace

std::vector<double> nice_ticks(double lo, double hi, int target) {
  if (!(hi > lo)) return {lo};
  double raw = (hi - lo) / std::max(1, target);
  double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double f = raw / mag, step = f <= 1 ? mag : f <= 2 ? 2 * mag : f <= 5 ? 5 * mag : 10 * mag;
  std::vector<double> t;
  for (double v = std::ceil(lo / step - 1e-9) * step; v <= hi + step * 1e-9; v += step)
    t.push_back(std::abs(v) < step * 1e-9 ? 0.0 : v);
  return t;
}

std::string tick_label(double v, double step) {
  char buf[32];
  double a = std::abs(step);
  if (v == 0) return "0";
  if (std::abs(v) >= 1e5 || std::abs(v) < 1e-3) std::snprintf(buf, sizeof buf, "%.0e", v);
  else {
    int dec = a >= 1 ? 0 : static_cast<int>(std::ceil(-std::log10(a) - 1e-9));
    std::snprintf(buf, sizeof buf, "%.*f", std::clamp(dec, 0, 6), v);
  }
  return buf;
}

cv::Mat plot_lines(const std::vector<Series>& series, const PlotOptions& o) {
  VKDBA_CHECK(o.width >= 200 && o.height >= 150, "plot size ", o.height, "x", o.width, " too small");
  cv::Mat img(o.height, o.width, CV_8UC3, kWhite);
  double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
  for (const auto& s : series) {
    VKDBA_CHECK(s.x.size() == s.y.size(), "plot series '", s.name, "' has ", s.x.size(),
                " x values but ", s.y.size(), " y values");
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i]) || (o.log_y && s.y[i] <= 0)) continue;
      double y = o.log_y ? std::log10(s.y[i]) : s.y[i];
      x0 = std::min(x0, s.x[i]), x1 = std::max(x1, s.x[i]);
      y0 = std::min(y0, y), y1 = std::max(y1, y);
    }
  }
  if (!std::isfinite(x0)) x0 = 0, x1 = 1, y0 = 0, y1 = 1;  // nothing to draw: empty axes
  if (x1 <= x0) x0 -= 0.5, x1 += 0.5;
  if (y1 <= y0) {
    double d = std::max(std::abs(y0) * 0.1, 0.5);
    y0 -= d, y1 += d;
  } else {
    double pad = 0.05 * (y1 - y0);
    y0 -= pad, y1 += pad;
  }
  Axes ax{cv::Rect(78, 44, o.width - 78 - 24, o.height - 44 - 56), x0, x1, y0, y1, o.log_y};
  draw_frame(img, ax, o);
  cv::Mat clip = img(ax.area);  // lines stay inside the axes
  Axes inner = ax;
  inner.area.x = 0, inner.area.y = 0;
  std::vector<std::string> names;
  for (size_t i = 0; i < series.size(); ++i) {
    const auto& s = series[i];
    if (o.smooth > 1 && s.y.size() > static_cast<size_t>(o.smooth)) {
      draw_polyline(clip, inner, s.x, s.y, faint(palette(i)), 1);
      draw_polyline(clip, inner, s.x, moving_average(s.y, o.smooth), palette(i), 2);
    } else {
      draw_polyline(clip, inner, s.x, s.y, palette(i), 2);
    }
    names.push_back(s.name);
  }
  cv::rectangle(img, ax.area, kBlack, 1);
  draw_legend(img, ax, names);
  return img;
}

cv::Mat plot_trajectories_top(const std::vector<PoseList>& trajs,
                              const std::vector<std::string>& names, const PlotOptions& o) {
  VKDBA_CHECK(trajs.size() == names.size(), "trajectory plot: ", trajs.size(),
              " trajectories but ", names.size(), " names");
  cv::Mat img(o.height, o.width, CV_8UC3, kWhite);
  double x0 = INFINITY, x1 = -INFINITY, z0 = INFINITY, z1 = -INFINITY;
  for (const auto& t : trajs)
    for (const auto& p : t) {
      x0 = std::min(x0, p(0, 3)), x1 = std::max(x1, p(0, 3));
      z0 = std::min(z0, p(2, 3)), z1 = std::max(z1, p(2, 3));
    }
  if (!std::isfinite(x0)) x0 = -1, x1 = 1, z0 = -1, z1 = 1;
  cv::Rect area(78, 44, o.width - 78 - 24, o.height - 44 - 56);
  // Equal aspect: widen the narrower range about its centre.
  double span = std::max({x1 - x0, (z1 - z0) * area.width / double(area.height), 1e-6}) * 1.08;
  double cx = 0.5 * (x0 + x1), cz = 0.5 * (z0 + z1);
  double zspan = span * area.height / double(area.width);
  Axes ax{area, cx - span / 2, cx + span / 2, cz - zspan / 2, cz + zspan / 2, false};
  PlotOptions lo = o;
  if (lo.xlabel.empty()) lo.xlabel = "x (m)";
  if (lo.ylabel.empty()) lo.ylabel = "z (m)";
  draw_frame(img, ax, lo);
  cv::Mat clip = img(area);
  Axes inner = ax;
  inner.area.x = 0, inner.area.y = 0;
  for (size_t i = 0; i < trajs.size(); ++i) {
    std::vector<double> x, z;
    for (const auto& p : trajs[i]) x.push_back(p(0, 3)), z.push_back(p(2, 3));
    draw_polyline(clip, inner, x, z, palette(i), 2);
    if (!x.empty()) {
      cv::Point2d s = inner.map(x[0], z[0]);
      cv::circle(clip, cv::Point(static_cast<int>(s.x), static_cast<int>(s.y)), 5, palette(i), 2,
                 cv::LINE_AA);
    }
  }
  cv::rectangle(img, area, kBlack, 1);
  draw_legend(img, ax, names);
  return img;
}

cv::Mat to_display(const cv::Mat& m) {
  VKDBA_CHECK(!m.empty(), "picture is empty");
  cv::Mat out;
  if (m.depth() == CV_8U && m.channels() == 3) return m.clone();
  if (m.depth() == CV_8U && m.channels() == 1) {
    cv::cvtColor(m, out, cv::COLOR_GRAY2BGR);
    return out;
  }
  if (m.depth() == CV_8U && m.channels() == 4) {
    cv::cvtColor(m, out, cv::COLOR_BGRA2BGR);
    return out;
  }
  if ((m.depth() == CV_32F || m.depth() == CV_64F) && m.channels() == 3) {
    cv::Mat rgb;
    m.convertTo(rgb, CV_8U, 255.0);
    cv::cvtColor(rgb, out, cv::COLOR_RGB2BGR);
    return out;
  }
  VKDBA_CHECK(m.channels() == 1, "picture of type ", m.type(), " cannot be displayed");
  cv::Mat d;
  m.convertTo(d, CV_32F);
  double valid = cv::countNonZero(d > 0) / static_cast<double>(d.total());
  out = colorize_depth(d);
  if (valid < 0.5) {
    // Sparse lidar depth: grow each point so it shows at report size; empty pixels stay black.
    cv::Mat mask = d > 0, grown, out_grown;
    cv::Mat k = cv::getStructuringElement(cv::MORPH_RECT, {3, 3});
    cv::Mat black = cv::Mat::zeros(out.size(), out.type());
    out.copyTo(black, mask);
    cv::dilate(black, out_grown, k);
    out = out_grown;
  }
  return out;
}

cv::Mat picture_grid(const std::vector<std::vector<cv::Mat>>& rows,
                     const std::vector<std::string>& titles, int cell_width) {
  VKDBA_CHECK(!rows.empty(), "picture grid: no rows");
  VKDBA_CHECK(cell_width >= 32, "picture grid: cell width ", cell_width, " too small");
  size_t cols = titles.size();
  for (const auto& r : rows) cols = std::max(cols, r.size());
  const int gap = 6, title_h = titles.empty() ? 0 : 28;
  std::vector<std::vector<cv::Mat>> cells(rows.size());
  std::vector<int> row_h(rows.size(), 0);
  for (size_t r = 0; r < rows.size(); ++r)
    for (const auto& m : rows[r]) {
      cv::Mat d = to_display(m), s;
      int h = std::max(1, static_cast<int>(std::lround(d.rows * double(cell_width) / d.cols)));
      cv::resize(d, s, {cell_width, h}, 0, 0, cv::INTER_AREA);
      row_h[r] = std::max(row_h[r], h);
      cells[r].push_back(s);
    }
  int W = gap + static_cast<int>(cols) * (cell_width + gap), H = gap + title_h;
  for (int h : row_h) H += h + gap;
  cv::Mat img(H, W, CV_8UC3, kWhite);
  for (size_t c = 0; c < titles.size(); ++c) {
    cv::Size ts = text_size(titles[c], 0.55);
    text(img, titles[c], {gap + static_cast<int>(c) * (cell_width + gap) + (cell_width - ts.width) / 2,
                          gap + 20}, 0.55, kBlack);
  }
  int y = gap + title_h;
  for (size_t r = 0; r < cells.size(); ++r) {
    for (size_t c = 0; c < cells[r].size(); ++c) {
      int x = gap + static_cast<int>(c) * (cell_width + gap);
      cells[r][c].copyTo(img(cv::Rect(x, y, cells[r][c].cols, cells[r][c].rows)));
    }
    y += row_h[r] + gap;
  }
  return img;
}

}  // namespace vkdba::eval
