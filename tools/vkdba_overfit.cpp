// vkdba_overfit: a learning check. Trains the model on ONE batch of the generated dataset for
// N steps and prints, per step, the photometric loss beside the identity (unwarped) loss of the
// same batch and the gradient norm of each parameter group (depth encoder, depth decoder, pose
// networks, BA). A model whose backward chain and optimiser work drives the photometric loss
// well below the identity loss within a few dozen steps.
//   vkdba_overfit [--data DIR] [--steps N] [--lr X] [--pose-lr-scale X] [--ba off|on|prior]
//   vkdba_overfit --baselines   (scores the ground truth, a flat map and a ground plane)
#include <cmath>
#include <cstdio>
#include <map>
#include <string>

#include "host/data/gen/dataset.h"
#include "host/eval/drivers.h"
#include "host/model/model.h"
#include "host/runtime/runtime.h"
#include "host/train/trainer.h"

using namespace vkdba;

// Monodepth2's per-pixel loss 0.15 L1 + 0.85 (1 - SSIM) / 2 is close to a constant times L1
// on these images; the identity reference is the per-pixel minimum L1 over the sources (what
// auto-masking compares against), times the L1 share, so it is a rough guide, not the exact
// masked loss.
static double identity_l1(const model::StepInputs& in) {
  const size_t n = in.target.size();
  double s = 0;
  for (size_t i = 0; i < n; ++i) {
    double m = 1e9;
    for (auto& src : in.sources) m = std::min(m, static_cast<double>(std::fabs(src[i] - in.target[i])));
    s += m;
  }
  return s / n;
}

int main(int argc, char** argv) {
  try {
    std::string data = "runs/data", ba = "off";
    int steps = 40;
    bool baselines = false;
    double lr = 2e-4, pose_lr_scale = 1;
    for (int i = 1; i < argc; ++i) {
      const std::string f = argv[i];
      auto val = [&]() -> std::string {
        if (i + 1 >= argc) fail(f, " needs a value");
        return argv[++i];
      };
      if (f == "--data") data = val();
      else if (f == "--steps") steps = std::stoi(val());
      else if (f == "--lr") lr = std::stod(val());
      else if (f == "--pose-lr-scale") pose_lr_scale = std::stod(val());
      else if (f == "--ba") ba = val();
      else if (f == "--baselines") baselines = true;
      else fail("unknown option '", f, "' (--data DIR, --steps N, --lr X, --pose-lr-scale X, --ba off|on|prior, --baselines)");
    }
    Device dev;
    train::TrainConfig tc;
    tc.model = model::preset_config("cpu");
    tc.model.ba = model::parse_ba_mode(ba);
    const auto ds = data::generate_default_dataset(data, 0, tc.model.height, tc.model.width);
    tc.data.root = ds.root;
    tc.data.split_file = ds.train_split;
    tc.data.height = tc.model.height;
    tc.data.width = tc.model.width;
    tc.data.batch = tc.model.batch;
    tc.data.snippet = tc.model.sources + 1;
    tc.data.augment = false;
    tc.lr = static_cast<float>(lr);
    tc.pose_lr_scale = static_cast<float>(pose_lr_scale);
    tc.progress = false;
    if (baselines) {
      // The evaluation path scored with known answers: the ground truth itself (~0), a flat
      // map, and an inverse-of-row ground plane (near at the bottom), which must beat flat.
      eval::SplitEvalOptions so;
      so.progress = false;
      std::vector<cv::Mat> gts;
      so.on_frame = [&](int64_t, const cv::Mat&, const cv::Mat& gt, const cv::Mat&) { gts.push_back(gt.clone()); };
      auto flat = [](const cv::Mat& rgb) { return cv::Mat(rgb.rows, rgb.cols, CV_32F, cv::Scalar(10.0f)); };
      const auto rf = eval::evaluate_depth_split(ds.root, ds.test_split, flat, so);
      so.on_frame = nullptr;
      size_t k = 0;
      const auto rg = eval::evaluate_depth_split(ds.root, ds.test_split, [&](const cv::Mat&) {
        cv::Mat g = gts.at(k++).clone();
        g.setTo(1.0f, g <= 0);  // no lidar there: masked by the metric anyway
        return g;
      }, so);
      const auto rp = eval::evaluate_depth_split(ds.root, ds.test_split, [](const cv::Mat& rgb) {
        cv::Mat d(rgb.rows, rgb.cols, CV_32F);
        for (int y = 0; y < rgb.rows; ++y)
          d.row(y).setTo(std::min(80.0, 1.0 / std::max(static_cast<double>(y) / rgb.rows - 0.45, 0.0125)));
        return d;
      }, so);
      std::printf("abs_rel: ground truth %.4f, flat %.4f, ground plane %.4f\n", rg.mean.abs_rel, rf.mean.abs_rel,
                  rp.mean.abs_rel);
      return 0;
    }
    train::Trainer tr(dev, tc);
    data::Loader loader(tc.data);
    loader.start_epoch(0);
    data::Batch b;
    if (!loader.next(b)) fail("the training split ", ds.train_split, " has no batch");
    const auto in = model::make_step_inputs(b, tc.model);
    std::printf("identity min-L1 over sources: %.5f (x0.15 + SSIM share in the loss)\n", identity_l1(in));
    auto& P = tr.params();
    auto group = [](const std::string& n) {
      if (n.rfind("encoder.", 0) == 0) return "depth_encoder";
      if (n.rfind("depth.", 0) == 0) return "depth_decoder";
      if (n.rfind("pose", 0) == 0) return "pose";
      if (n.rfind("ba.", 0) == 0) return "ba";
      return "other";
    };
    for (int s = 1; s <= steps; ++s) {
      auto t = tr.step(in);
      std::map<std::string, double> g;
      const auto grads = P.grads().download();
      for (size_t i = 0; i < P.size(); ++i) {
        const auto& e = P.entry(static_cast<int>(i));
        if (!e.trainable) continue;
        double ss = 0;
        int64_t numel = 1;
        for (auto d : e.shape) numel *= d;
        for (int64_t k = 0; k < numel; ++k) ss += double(grads[e.offset + k]) * grads[e.offset + k];
        g[group(e.name)] += ss;
      }
      std::printf("step %3d loss %.5f photo0 %.5f smooth0 %.2e |g| %.3e", s, t["loss"], t["photometric_0"],
                  t["smoothness_0"], t["grad_norm"]);
      for (auto& [k, v] : g) std::printf(" %s %.2e", k.c_str(), std::sqrt(v));
      std::printf("\n");
      std::fflush(stdout);
    }
    auto T = tr.model().executor().tensor(tr.model().pose_out).download();
    std::printf("pose of batch 0 source 0: t = (%.4f %.4f %.4f)\n", T[3], T[7], T[11]);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vkdba_overfit: %s\n", e.what());
    return 1;
  }
}
