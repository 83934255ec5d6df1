// vkdba_overfit: a learning check. Trains the model on ONE batch of the generated dataset for
// N steps and prints, per step, the photometric loss beside the identity (unwarped) loss of the
// same batch and the gradient norm of each parameter group (depth encoder, depth decoder, pose
// networks, BA). A model whose backward chain and optimiser work drives the photometric loss
// well below the identity loss within a few dozen steps.
//   vkdba_overfit [--data DIR] [--steps N] [--lr X] [--pose-lr-scale X] [--ba off|on|prior] [--init-depth X]
//                 [--disp-heads independent|residual] (the main command's options: vkdba_overfit --help)
//                 (prints the loss, gradient norms and, every 10 steps, the batch's own depth abs_rel)
//   vkdba_overfit --baselines   (scores the ground truth, a flat map and a ground plane)
//   vkdba_overfit --gt-check    (the first batch warped with the generator's exact depth and pose)
//   vkdba_overfit --exact-pose --ba off --depth-norm none
//                               (depth alone, learnt with the generator's exact poses)
//   vkdba_overfit --pose-check CKPT [--ba off] [--translation-scale X] [--depth-norm N]
//                               (a checkpoint's pose network against the exact translations)
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>

#include <sstream>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include "host/cli/command_line.h"
#include "host/data/gen/dataset.h"
#include "host/data/image_io.h"
#include "host/data/odometry.h"
#include "host/train/step_inputs.h"
#include "kernels/photometric_ref.h"
#include "kernels/warp_ref.h"
#include "host/eval/depth_metrics.h"
#include "host/eval/drivers.h"
#include "host/model/model.h"
#include "host/runtime/runtime.h"
#include "host/train/checkpoint.h"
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

// The exact pose mapping the target's camera to that of the frame `offset` frames away (the
// generator's poses_cam0.txt is in the odometry poses format).
static Eigen::Matrix4d exact_pose(const std::string& root, const std::string& id, int offset) {
  std::istringstream is(id);
  std::string drive;
  long frame = 0;
  is >> drive >> frame;
  const auto P = data::read_odometry_poses(root + "/" + drive + "/exact/poses_cam0.txt");
  return P.at(frame + offset).inverse() * P.at(frame);
}

// The generator's exact depth of batch image bi at the batch's size (0 where there is none).
static cv::Mat exact_depth(const std::string& root, const data::Batch& b, int bi) {
  std::istringstream is(b.ids[bi]);
  std::string drive, side;
  long frame = 0;
  is >> drive >> frame >> side;
  char name[32];
  std::snprintf(name, sizeof name, "%010ld.png", frame);
  cv::Mat d = data::load_depth_png(root + "/" + drive + "/exact/depth_0" + (side == "r" ? "3" : "2") + "/" + name);
  cv::resize(d, d, cv::Size(b.W, b.H), 0, 0, cv::INTER_NEAREST);
  return d;
}

// abs_rel of the network's own depth on the batch it is fitting (median-scaled per image, the
// lower 59% of rows as the Garg crop keeps, exact depth in (0, 80]): whether depth can be
// learnt at all, apart from generalising to the test drive.
// values: the sigmoid disparity (min_depth > 0) or a depth (min_depth = 0).
static double batch_abs_rel(const std::string& root, const data::Batch& b, const std::vector<float>& values,
                            float min_depth, float max_depth) {
  double sum = 0;
  int64_t n = 0;
  for (int bi = 0; bi < b.B; ++bi) {
    const cv::Mat g = exact_depth(root, b, bi);
    std::vector<double> gt, pr;
    for (int y = static_cast<int>(0.40810811 * b.H); y < b.H; ++y)
      for (int x = 0; x < b.W; ++x) {
        const float v = g.at<float>(y, x);
        if (v <= 0 || v > 80) continue;
        const double s = values[(static_cast<size_t>(bi) * b.H + y) * b.W + x];
        gt.push_back(v);
        pr.push_back(min_depth > 0 ? 1.0 / (1.0 / max_depth + (1.0 / min_depth - 1.0 / max_depth) * s) : s);
      }
    if (gt.empty()) continue;
    std::vector<double> gs = gt, ps = pr;
    const double scale = eval::median_of(gs) / eval::median_of(ps);
    for (size_t i = 0; i < gt.size(); ++i) sum += std::abs(pr[i] * scale - gt[i]) / gt[i], ++n;
  }
  return n ? sum / n : 0.0;
}

// The data's conventions checked with the generator's exact answers: the first batch's sources
// warped into the target with the exact depth and the exact relative pose must match the
// target far better than the unwarped sources, and better than with half or double the
// translation. A frame-order, pose-direction or intrinsics mismatch shows up here at once.
static void gt_check(const std::string& root, const data::Batch& b, const model::StepInputs& in, int S) {
  const int B = b.B, H = b.H, W = b.W, mid = b.S / 2;
  ref::ImageDims id{B, 3, H, W};
  std::vector<double> target(in.target.begin(), in.target.end());
  auto loss_of = [&](double tscale, bool flat, bool ident) {
    std::vector<double> depth(static_cast<size_t>(B) * H * W), pose(static_cast<size_t>(B) * S * 16);
    for (int bi = 0; bi < B; ++bi) {
      const cv::Mat d = exact_depth(root, b, bi);
      double mean = 0;
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          float v = d.at<float>(y, x);
          if (v <= 0) v = 200;  // sky or beyond the PNG's range
          depth[(static_cast<size_t>(bi) * H + y) * W + x] = v;
          mean += v;
        }
      mean /= H * W;
      if (flat)
        for (int k = 0; k < H * W; ++k) depth[static_cast<size_t>(bi) * H * W + k] = mean;
      // Loader frame order: sources in time order around the target.
      std::vector<int> offsets;
      for (int f = 0; f < b.S; ++f)
        if (f != mid) offsets.push_back(f - mid);
      for (int k = 0; k < S; ++k) {
        Eigen::Matrix4d T = exact_pose(root, b.ids[bi], offsets[k]);
        T.block<3, 1>(0, 3) *= tscale;
        if (ident) T = Eigen::Matrix4d::Identity();
        for (int e = 0; e < 16; ++e) pose[(static_cast<size_t>(bi) * S + k) * 16 + e] = T(e / 4, e % 4);
      }
    }
    const std::vector<double> Kd(in.K.begin(), in.K.end());
    std::vector<std::vector<double>> reproj;
    for (int s = 0; s < S; ++s) {
      std::vector<double> srcimg(in.sources[s].begin(), in.sources[s].end()), warped, mask;
      ref::warp_forward({B, 3, H, W, S, s}, srcimg, depth, pose, Kd, warped, mask);
      reproj.push_back(ref::photometric_map(id, warped, target, 0.85));
    }
    double sum = 0;
    const size_t n = reproj[0].size();
    for (size_t i = 0; i < n; ++i) {
      double m = 1e9;
      for (int s = 0; s < S; ++s) m = std::min(m, reproj[s][i]);
      sum += m;
    }
    return sum / n;
  };
  std::printf("per-pixel min photometric error over sources (no automask):\n"
              "  exact depth + exact pose   %.5f\n  identity (unwarped)        %.5f\n"
              "  exact depth, t x0.5        %.5f\n  exact depth, t x2          %.5f\n"
              "  flat depth + exact pose    %.5f\n  exact depth, t x -1        %.5f\n",
              loss_of(1, false, false), loss_of(1, false, true), loss_of(0.5, false, false), loss_of(2, false, false),
              loss_of(1, true, false), loss_of(-1, false, false));
  std::printf("flat depth, exact pose with its translation scaled by k:\n");
  for (double k : {0.0, 0.003, 0.01, 0.03, 0.1, 0.3, 0.6, 1.0, 1.5})
    std::printf("  k %.3f: %.5f (exact depth: %.5f)\n", k, loss_of(k, true, false), loss_of(k, false, false));
}

// The pose network of a checkpoint on consecutive frames of a sequence: the cosine between its
// translation and the exact one, and both sizes. ATE says whether poses are good; this says why
// not (no motion predicted, a random direction, or the wrong sign).
static void pose_check(Device& dev, const std::string& ckpt, const model::ModelConfig& m, const std::string& images,
                       const std::string& poses_file, int stride_name) {
  graph::ParamStore params;
  model::register_parameters(params, m);
  params.allocate(dev);
  train::load_weights(ckpt, params, m.to_metadata());
  model::ModelConfig alone = m;  // the pose network's own output, also for BA checkpoints
  alone.ba = model::BAMode::Off;
  model::PoseInference net(dev, params, alone, 4);
  const std::vector<Eigen::Matrix4d> P = data::read_odometry_poses(poses_file);
  auto planes = [&](int i) {
    char name[32];
    std::snprintf(name, sizeof name, "%0*d.png", stride_name, i);
    cv::Mat rgb = data::load_image(images + "/" + name), r;
    cv::resize(rgb, r, cv::Size(m.width, m.height), 0, 0, cv::INTER_AREA);
    std::vector<float> p(static_cast<size_t>(3) * m.height * m.width);
    for (int y = 0; y < m.height; ++y)
      for (int x = 0; x < m.width; ++x)
        for (int c = 0; c < 3; ++c) p[(static_cast<size_t>(c) * m.height + y) * m.width + x] = r.at<cv::Vec3f>(y, x)[c];
    return p;
  };
  double cs = 0, np = 0, ng = 0;
  int n = 0;
  for (int i = 0; i + 4 < static_cast<int>(P.size()) && n < 40; i += 4) {
    std::vector<std::pair<std::vector<float>, std::vector<float>>> pairs;
    for (int k = 0; k < 4; ++k) pairs.push_back({planes(i + k), planes(i + k + 1)});
    auto T = net.run(pairs);
    for (int k = 0; k < 4; ++k, ++n) {
      const Eigen::Vector3d tp(T[k][3], T[k][7], T[k][11]);
      const Eigen::Vector3d tg = (P[i + k + 1].inverse() * P[i + k]).block<3, 1>(0, 3);
      cs += tp.dot(tg) / (tp.norm() * tg.norm() + 1e-12);
      np += tp.norm();
      ng += tg.norm();
      if (n < 6) std::printf("  pair %d: predicted t (%.5f %.5f %.5f), exact (%.4f %.4f %.4f)\n", i + k, tp[0], tp[1], tp[2], tg[0], tg[1], tg[2]);
    }
  }
  std::printf("%s: %d pairs, mean cosine(predicted t, exact t) %.3f, mean |t| predicted %.5f, exact %.4f\n",
              images.c_str(), n, cs / n, np / n, ng / n);
}

// The evaluation path scored with known answers: the ground truth itself (~0), a flat map, and
// an inverse-of-row ground plane (near at the bottom), which must beat flat.
static void print_baselines(const data::GeneratedDataset& ds) {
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
}

// The steps on the one batch: the loss terms, the gradient norm per parameter group and, every
// 10 steps, the batch's own depth abs_rel.
static void run_steps(train::Trainer& tr, const model::StepInputs& in, const data::Batch& b, const std::string& root,
                      const model::ModelConfig& mc, int64_t steps) {
  auto& P = tr.params();
  auto group = [](const std::string& n) {
    if (n.rfind("encoder.", 0) == 0) return "depth_encoder";
    if (n.rfind("depth.", 0) == 0) return "depth_decoder";
    if (n.rfind("pose", 0) == 0) return "pose";
    if (n.rfind("ba.", 0) == 0) return "ba";
    return "other";
  };
  for (int k = 0; k < 2; ++k) {
    const Eigen::Matrix4d T = exact_pose(root, b.ids[0], k == 0 ? -1 : 1);
    std::printf("exact pose of batch 0 source %d: t = (%.4f %.4f %.4f)\n", k, T(0, 3), T(1, 3), T(2, 3));
  }
  for (int s = 1; s <= steps; ++s) {
    auto t = tr.step(in);
    {
      auto T = tr.model().executor().tensor(tr.model().pose_out).download();
      std::printf("  t(b0,s0) = (%.5f %.5f %.5f) t(b0,s1) = (%.5f %.5f %.5f)\n", T[3], T[7], T[11], T[19], T[23], T[27]);
    }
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
    std::printf("step %3d loss %.5f photo %.5f %.5f %.5f %.5f smooth0 %.2e |g| %.3e", s, t["loss"], t["photometric_0"],
                t["photometric_1"], t["photometric_2"], t["photometric_3"], t["smoothness_0"], t["grad_norm"]);
    if (s % 10 == 0 || s == 1)
      std::printf(" batch_abs_rel %.4f", batch_abs_rel(root, b, tr.model().executor().tensor(tr.model().disp0).download(),
                                                      mc.min_depth, mc.max_depth));
    if ((s % 10 == 0 || s == 1) && mc.ba != model::BAMode::Off)
      std::printf(" (after BA %.4f)", batch_abs_rel(root, b, tr.model().executor().tensor(tr.model().depth_out).download(), 0, 0));
    for (auto& [k, v] : g) std::printf(" %s %.2e", k.c_str(), std::sqrt(v));
    std::printf("\n");
    std::fflush(stdout);
  }
}

int main(int argc, char** argv) {
  // The main command's options, by the same names and checks; a learning check's own defaults:
  // BA off, 40 steps at Monodepth2's rate.
  cli::Settings base = cli::preset_settings("cpu");
  base.train.model.ba = model::BAMode::Off;
  base.train.steps = 40;
  base.train.lr = 2e-4f;
  CLI::App app{"vkdba_overfit: trains the model on one batch and prints the loss beside the identity loss, the "
               "gradient norm of each parameter group and, every 10 steps, the batch's own depth abs_rel"};
  cli::report_parse_errors(app, "vkdba_overfit");
  bool baselines = false, gtcheck = false, exactpose = false;
  std::string posecheck;
  app.add_flag("--baselines", baselines, "score the ground truth, a flat map and a ground plane");
  app.add_flag("--gt-check", gtcheck, "the first batch warped with the generator's exact depth and pose");
  app.add_flag("--exact-pose", exactpose, "depth alone, learnt with the generator's exact poses (--ba off --depth-norm none)");
  app.add_option("--pose-check", posecheck, "a checkpoint's pose network against the exact translations")->type_name("CKPT");
  try {
    cli::TableOptions table(app, {"--data", "--steps", "--lr", "--pose-lr-scale", "--ba", "--translation-scale", "--depth-norm",
                                  "--init-depth", "--synthesis-depth", "--disp-heads"}, &base);
    try {
      app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
      return app.exit(e) == 0 ? 0 : 1;
    }
    cli::Settings set = base;
    cli::apply(table.given(), set);
    const int64_t steps = set.train.steps;
    Device dev;
    train::TrainConfig tc;
    tc.model = set.train.model;
    if (exactpose) {
      // The generator's poses are in metres, so the depth must be too: no normalisation.
      if (tc.model.ba != model::BAMode::Off || tc.model.depth_norm != model::DepthNorm::None)
        fail("--exact-pose needs --ba off and --depth-norm none (the exact poses are in metres)");
      tc.model.given_pose = true;
    }
    const auto ds = data::generate_default_dataset(set.data, 0, tc.model.height, tc.model.width);
    tc.data.root = ds.root;
    tc.data.split_file = ds.train_split;
    tc.data.height = tc.model.height;
    tc.data.width = tc.model.width;
    tc.data.batch = tc.model.batch;
    tc.data.snippet = tc.model.sources + 1;
    tc.data.augment = false;
    tc.lr = set.train.lr;
    tc.pose_lr_scale = set.train.pose_lr_scale;
    tc.progress = false;
    if (!posecheck.empty()) {
      pose_check(dev, posecheck, tc.model, ds.odometry_root + "/sequences/09/image_2", ds.odometry_root + "/poses/09.txt", 6);
      pose_check(dev, posecheck, tc.model, ds.root + "/2011_09_26/2011_09_26_drive_0001_sync/image_02/data",
                 ds.root + "/2011_09_26/2011_09_26_drive_0001_sync/exact/poses_cam0.txt", 10);
      return 0;
    }
    if (baselines) {
      print_baselines(ds);
      return 0;
    }
    train::Trainer tr(dev, tc);
    data::Loader loader(tc.data);
    loader.start_epoch(0);
    data::Batch b;
    if (!loader.next(b)) fail("the training split ", ds.train_split, " has no batch");
    auto in = train::make_step_inputs(b, tc.model);
    if (exactpose) {
      // [B, S, 4, 4]: the sources in time order around the target, as the loader gives them.
      const int mid = b.S / 2;
      for (int bi = 0; bi < b.B; ++bi)
        for (int f = 0; f < b.S; ++f) {
          if (f == mid) continue;
          const Eigen::Matrix4d T = exact_pose(ds.root, b.ids[bi], f - mid);
          for (int e = 0; e < 16; ++e) in.pose.push_back(static_cast<float>(T(e / 4, e % 4)));
        }
    }
    std::printf("identity min-L1 over sources: %.5f (x0.15 + SSIM share in the loss)\n", identity_l1(in));
    if (gtcheck) {
      gt_check(ds.root, b, in, tc.model.sources);
      return 0;
    }
    run_steps(tr, in, b, ds.root, tc.model, steps);
    auto T = tr.model().executor().tensor(tr.model().pose_out).download();
    std::printf("pose of batch 0 source 0: t = (%.4f %.4f %.4f)\n", T[3], T[7], T[11]);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vkdba_overfit: %s\n", e.what());
    return 1;
  }
}
