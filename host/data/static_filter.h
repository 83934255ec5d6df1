#pragma once
// Static-frame removal (SfMLearner's preprocessing): walking a video in order, a frame is kept
// when the mean optical-flow magnitude between it and the last kept frame reaches a threshold,
// so frames taken while the car stands (or creeps) are dropped. Flow is OpenCV's Farneback on
// grey images at the size given (the loader uses the network input size, so the threshold is
// in input pixels). The first frame is always kept.
#include <functional>
#include <opencv2/core.hpp>
#include <vector>

namespace vkdba::data {

class ThreadPool;

// Mean |flow| in pixels between two grey CV_8U images of one size.
double mean_flow_magnitude(const cv::Mat& a, const cv::Mat& b);

// frames(i) returns frame i as grey CV_8U at the working size. Returns the kept indices.
// threads: the consecutive-frame flows are computed in parallel.
std::vector<int> filter_static_frames(int n_frames, const std::function<cv::Mat(int)>& frames, double threshold_px,
                                      int threads);

}  // namespace vkdba::data
