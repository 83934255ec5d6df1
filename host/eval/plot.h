#pragma once
// Small plotting for reports, drawn with OpenCV: line charts with axes, "nice" ticks, labels
// and a legend; a top-down view of trajectories; a grid of pictures with column titles.
#include <opencv2/core.hpp>

#include <string>
#include <vector>

#include "host/eval/pose_eval.h"

namespace vkdba::eval {

struct Series {
  std::string name;
  std::vector<double> x, y;  // non-finite y values break the line
};

struct PlotOptions {
  int width = 900, height = 500;
  std::string title, xlabel, ylabel;
  bool log_y = false;
  // Moving-average window: > 1 draws the raw series faintly and the average on top.
  int smooth = 1;
};

// Tick positions 1/2/5 x 10^k covering [lo, hi] with about `target` ticks.
std::vector<double> nice_ticks(double lo, double hi, int target = 6);
// Tick label text: short, without trailing zeros ("0.25", "1e+04", "300").
std::string tick_label(double v, double step);

// BGR picture of the series.
cv::Mat plot_lines(const std::vector<Series>& series, const PlotOptions& opts);

// Trajectories from above: camera x (right) horizontally, z (forward) upwards, equal aspect.
// Each trajectory is drawn with its own colour; the start is marked. names.size() must match.
cv::Mat plot_trajectories_top(const std::vector<PoseList>& trajectories,
                              const std::vector<std::string>& names, const PlotOptions& opts);

// Any picture as displayable BGR bytes: 8-bit grey/BGR kept, float 3-channel taken as RGB in
// [0,1], float single-channel taken as depth and shown as colourised disparity (sparse maps,
// mostly zeros, get their points enlarged so they can be seen).
cv::Mat to_display(const cv::Mat& picture);

// rows[r][c] pictures resized to cell_width (keeping aspect), with column titles on top.
cv::Mat picture_grid(const std::vector<std::vector<cv::Mat>>& rows,
                     const std::vector<std::string>& column_titles, int cell_width = 480);

}  // namespace vkdba::eval
