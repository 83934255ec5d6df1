// vkdba: the main command. With no arguments it generates a small dataset (once, cached),
// trains the cpu preset for 20 epochs, evaluates depth and pose on the generated test
// split and writes a report. Subcommands: all (the default), train, eval, infer.
#include <algorithm>
#include <array>
#include <Eigen/LU>
#include <opencv2/imgproc.hpp>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "host/data/gen/dataset.h"
#include "host/data/intrinsics.h"
#include "host/data/odometry.h"
#include "host/eval/drivers.h"
#include "host/eval/infer_io.h"
#include "host/eval/report.h"
#include "host/model/model.h"
#include "host/runtime/runtime.h"
#include "host/train/trainer.h"

using namespace vkdba;
namespace fs = std::filesystem;

static const char* kHelp = R"(vkdba: self-supervised depth and ego-motion with a feature-metric BA layer

usage: vkdba [command] [options]
commands:
  all     (default) generate the dataset if needed, train, evaluate, write the report
  train   train only (--resume continues a run)
  eval    evaluate a run's checkpoint on the test split and odometry sequence; write the report
  infer   depth maps for images, folders or videos: vkdba infer --run DIR --out DIR PATH...
options:
  --run DIR            run folder: checkpoint, log.jsonl, pictures, report (default runs/<preset>-ba-<mode>)
  --data DIR           dataset root; generated there when it holds no dataset (default runs/data)
  --preset cpu|paper   model size and input size (default cpu: 64x192)
  --ba off|on|prior    BA layer off (pose CNN only), on (the paper's, no prior), or on with the spec's
                       depth prior (default prior)
  --prior-weight X     mu of the depth prior with --ba prior (default 10)
  --ba-depth-gradient on|off  off: the BA layer reads the CNN's depth as a constant (no gradient
                       to the depth CNN through the layer; use with --synthesis-depth network|both)
  --steps N            stop after N steps in all
  --minutes M          stop after M minutes of training in this run (default: no limit)
  --epochs N           stop after N epochs (default 20, Monodepth2's: 1000 steps on the default data)
  --batch N            batch size (default 4)
  --lr X               Adam learning rate (default: the preset's; cpu 4e-4, paper 2e-4, Monodepth2's)
  --lr-step-epochs N   multiply the learning rate by --lr-step-factor every N epochs
                       (default 15, Monodepth2's schedule; 0: off)
  --lr-step-factor X   (default 0.1)
  --pose-lr-scale X    the pose networks' learning rate is lr times X (default 1)
  --max-depth X        depth of disparity 0 (default 100, Monodepth2's)
  --synthesis-depth refined|network|both  depth the scale-0 view synthesis uses with BA (default refined)
  --smoothness-order 1|2  edge-aware smoothness of first (Monodepth2) or second differences
  --smoothness-weight X   base weight of the smoothness term (default 1e-3, Monodepth2's)
  --loss-resolution input|scale  the photometric term of scales 1-3 at the input size from the
                       upsampled disparity (default, Monodepth2's) or at each scale's own size on
                       downsampled images (Monodepth's, SfMLearner's)
  --init-depth X       depth the disparity heads start at (default: sqrt(min * max depth); 0: Monodepth2's random bias)
  --depth-norm depth|disp|none  what BA and the warp see: depth / its mean, disparity / its mean, or raw depth
  --translation-scale X  t = X v for the pose network's 6-vector v (rotation stays 0.01 w)
  --seed N             seed of initialisation, data order and augmentation (default 0)
  --frame-stride N     frames between a snippet's neighbours (default 1)
  --data-seed N        seed of the generated dataset (default: --seed)
  --disp-heads independent|residual  Monodepth2's independent disparity heads, or each finer head a
                       correction to the upsampled coarser one (default independent)
  --decoder-channels A,B,C,D,E  depth-decoder widths from the finest scale to the coarsest
                       (default: the preset's; cpu 8,16,32,64,128, Monodepth2's 16,32,64,128,256)
  --decoder-bn on|off  batch norm after each depth-decoder conv but the heads (default off, Monodepth2)
  --ema X              keep an exponential moving average of the weights with decay X (0: none,
                       the default); eval, infer and the report then use the average
  --eval-weights ema|last  eval/infer: the moving average (default when trained with --ema) or the
                       last step's weights
  --resume             continue from the run's checkpoint
  --checkpoint-every N steps between checkpoints (default 100)
  --picture-every N    steps between pictures (default 100; 0 none)
  --val-every N        steps between validation losses (default 200)
  --profile-step N     write a per-kernel table and Chrome trace of step N into the run folder
  --check-ops          check every op's output for NaN/Inf each step (slow; for debugging)
  --ba-iterations N    BA iterations per level
  --max-images N       evaluate only the first N test images
  --test-split FILE    evaluate depth on this split list (default: the dataset's test_files.txt)
  --depth-head N       eval/infer: depth from disparity head N, upsampled (default 0, the model's
                       output; 1-3 are the coarser heads: a diagnostic of which head learns)
  --post-process       eval/infer: Monodepth's flip post-processing (the mean disparity of the image's
                       and the mirrored image's predictions; the field's "pp" rows)
  --out DIR            output folder (infer)
  --no-progress        no progress bars
  -h, --help           this text
)";

struct Args {
  std::string command = "all", run, data = "runs/data", preset = "cpu", ba = "prior", out, test_split;
  int64_t steps = 0, profile_step = -1, max_images = -1;
  int depth_head = 0;
  double minutes = -1, ema = 0, prior_weight = 10, lr = 0 /* the preset's */, lr_step_factor = 0.1, pose_lr_scale = 1, max_depth = 100, translation_scale = 0.01,
         init_depth = model::ModelConfig::kInitDepthGeometric;
  std::string depth_norm = "depth", synthesis_depth = "refined", loss_resolution = "input";
  int smoothness_order = 1;
  double smoothness_weight = 1e-3;
  int epochs = 20, lr_step_epochs = 15, batch = 4, checkpoint_every = 100, picture_every = 100, val_every = 200, ba_iterations = 0;
  uint64_t seed = 0;
  int64_t data_seed = -1;
  int frame_stride = 1;
  std::string decoder_bn = "off", disp_heads = "independent", decoder_channels, ba_depth_gradient = "on", eval_weights;
  bool resume = false, check_ops = false, progress = true, post_process = false;
  std::vector<std::string> inputs;
  std::vector<std::pair<std::string, std::string>> run_options;  // the kRunFlags given, in order
};

// The options that define a run's model, data and schedule. Training saves the ones given in the
// run folder (options.txt), so eval, infer and --resume need only --run; options given on
// their command line override the saved ones (and a checkpoint of another model is refused).
constexpr std::array<const char*, 27> kRunFlags = {
    "--data", "--preset", "--ba", "--batch", "--epochs", "--lr", "--lr-step-epochs", "--lr-step-factor",
    "--pose-lr-scale", "--max-depth", "--synthesis-depth", "--smoothness-order", "--smoothness-weight",
    "--init-depth", "--depth-norm", "--translation-scale", "--seed", "--frame-stride", "--data-seed",
    "--decoder-bn", "--disp-heads", "--ba-iterations", "--decoder-channels", "--prior-weight", "--ba-depth-gradient", "--ema",
    "--loss-resolution"};

static Args parse(int argc, char** argv) {
  Args a;
  int i = 1;
  if (argc > 1 && argv[1][0] != '-') {
    a.command = argv[1];
    if (a.command != "all" && a.command != "train" && a.command != "eval" && a.command != "infer")
      fail("unknown command '", a.command, "' (all, train, eval, infer; --help lists the options)");
    i = 2;
  }
  auto value = [&](const char* flag) -> std::string {
    if (i + 1 >= argc) fail(flag, " needs a value");
    return argv[++i];
  };
  for (; i < argc; ++i) {
    const std::string f = argv[i];
    if (std::find(kRunFlags.begin(), kRunFlags.end(), f) != kRunFlags.end() && i + 1 < argc)
      a.run_options.push_back({f, argv[i + 1]});
    try {
      if (f == "-h" || f == "--help") {
        std::cout << kHelp;
        std::exit(0);
      } else if (f == "--run") a.run = value("--run");
      else if (f == "--data") a.data = value("--data");
      else if (f == "--preset") a.preset = value("--preset");
      else if (f == "--ba") a.ba = value("--ba");
      else if (f == "--ema") a.ema = std::stod(value("--ema"));
      else if (f == "--eval-weights") a.eval_weights = value("--eval-weights");
      else if (f == "--prior-weight") a.prior_weight = std::stod(value("--prior-weight"));
      else if (f == "--ba-depth-gradient") a.ba_depth_gradient = value("--ba-depth-gradient");
      else if (f == "--out") a.out = value("--out");
      else if (f == "--steps") a.steps = std::stoll(value("--steps"));
      else if (f == "--minutes") a.minutes = std::stod(value("--minutes"));
      else if (f == "--epochs") a.epochs = std::stoi(value("--epochs"));
      else if (f == "--batch") a.batch = std::stoi(value("--batch"));
      else if (f == "--lr") {
        a.lr = std::stod(value("--lr"));
        if (!(a.lr > 0)) fail("--lr takes a positive rate, not ", a.lr);
      }
      else if (f == "--lr-step-epochs") a.lr_step_epochs = std::stoi(value("--lr-step-epochs"));
      else if (f == "--lr-step-factor") a.lr_step_factor = std::stod(value("--lr-step-factor"));
      else if (f == "--max-depth") a.max_depth = std::stod(value("--max-depth"));
      else if (f == "--synthesis-depth") a.synthesis_depth = value("--synthesis-depth");
      else if (f == "--smoothness-order") a.smoothness_order = std::stoi(value("--smoothness-order"));
      else if (f == "--smoothness-weight") a.smoothness_weight = std::stod(value("--smoothness-weight"));
      else if (f == "--loss-resolution") a.loss_resolution = value("--loss-resolution");
      else if (f == "--init-depth") a.init_depth = std::stod(value("--init-depth"));
      else if (f == "--depth-norm") a.depth_norm = value("--depth-norm");
      else if (f == "--translation-scale") a.translation_scale = std::stod(value("--translation-scale"));
      else if (f == "--pose-lr-scale") a.pose_lr_scale = std::stod(value("--pose-lr-scale"));
      else if (f == "--seed") a.seed = std::stoull(value("--seed"));
      else if (f == "--frame-stride") a.frame_stride = std::stoi(value("--frame-stride"));
      else if (f == "--data-seed") a.data_seed = std::stoll(value("--data-seed"));
      else if (f == "--decoder-bn") a.decoder_bn = value("--decoder-bn");
      else if (f == "--decoder-channels") a.decoder_channels = value("--decoder-channels");
      else if (f == "--disp-heads") a.disp_heads = value("--disp-heads");
      else if (f == "--checkpoint-every") a.checkpoint_every = std::stoi(value("--checkpoint-every"));
      else if (f == "--picture-every") a.picture_every = std::stoi(value("--picture-every"));
      else if (f == "--val-every") a.val_every = std::stoi(value("--val-every"));
      else if (f == "--profile-step") a.profile_step = std::stoll(value("--profile-step"));
      else if (f == "--ba-iterations") a.ba_iterations = std::stoi(value("--ba-iterations"));
      else if (f == "--max-images") a.max_images = std::stoll(value("--max-images"));
      else if (f == "--test-split") a.test_split = value("--test-split");
      else if (f == "--depth-head") a.depth_head = std::stoi(value("--depth-head"));
      else if (f == "--post-process") a.post_process = true;
      else if (f == "--resume") a.resume = true;
      else if (f == "--check-ops") a.check_ops = true;
      else if (f == "--no-progress") a.progress = false;
      else if (!f.empty() && f[0] == '-') fail("unknown option '", f, "' (--help lists them)");
      else a.inputs.push_back(f);
    } catch (const std::invalid_argument&) {
      fail("option ", f, " needs a number, got '", argv[i], "'");
    }
  }
  if (a.minutes < 0) a.minutes = 0;
  if (a.run.empty()) a.run = "runs/" + a.preset + "-ba-" + a.ba;
  return a;
}

static model::ModelConfig model_config(const Args& a) {
  model::ModelConfig m = model::preset_config(a.preset);
  m.ba = model::parse_ba_mode(a.ba);
  if (!(a.prior_weight >= 0)) fail("--prior-weight takes a number >= 0, not ", a.prior_weight);
  m.prior_weight = a.prior_weight;
  m.ba_depth_gradient = choice("--ba-depth-gradient", a.ba_depth_gradient, std::array{"off", "on"}) == 1;
  m.batch = a.batch;
  m.seed = a.seed;
  m.max_depth = static_cast<float>(a.max_depth);
  m.init_depth = static_cast<float>(a.init_depth);
  if (a.smoothness_order != 1 && a.smoothness_order != 2)
    fail("--smoothness-order takes 1 or 2, not ", a.smoothness_order);
  m.smoothness_order = a.smoothness_order;
  m.smoothness_weight = static_cast<float>(a.smoothness_weight);
  m.loss_at_scale_resolution = choice("--loss-resolution", a.loss_resolution, std::array{"input", "scale"}) == 1;
  m.synthesis = model::parse_synthesis_depth(a.synthesis_depth);
  if (!m.ba_depth_gradient && m.synthesis == model::SynthesisDepth::Refined)
    fail("--ba-depth-gradient off with --synthesis-depth refined leaves the finest disparity head without a gradient: "
         "add --synthesis-depth network or both");
  m.decoder.batchnorm = choice("--decoder-bn", a.decoder_bn, std::array{"off", "on"}) == 1;
  if (!a.decoder_channels.empty()) {
    std::vector<int> ch;
    std::stringstream ss(a.decoder_channels);
    for (std::string item; std::getline(ss, item, ',');) {
      try { ch.push_back(std::stoi(item)); } catch (const std::exception&) { ch.push_back(0); }
    }
    if (ch.size() != m.decoder.ch.size() || *std::min_element(ch.begin(), ch.end()) < 1)
      fail("--decoder-channels takes 5 positive widths separated by commas (finest first), not '", a.decoder_channels, "'");
    std::copy(ch.begin(), ch.end(), m.decoder.ch.begin());
  }
  m.decoder.residual_heads = choice("--disp-heads", a.disp_heads, std::array{"independent", "residual"}) == 1;
  m.translation_scale = static_cast<float>(a.translation_scale);
  m.depth_norm = model::parse_depth_norm(a.depth_norm);
  if (a.ba_iterations > 0) m.ba_options.iterations = a.ba_iterations;
  return m;
}

static data::GeneratedDataset dataset(const Args& a, const model::ModelConfig& m) {
  // The generator reuses a dataset it wrote before with the same configuration.
  const uint64_t seed = a.data_seed >= 0 ? static_cast<uint64_t>(a.data_seed) : a.seed;
  return data::generate_default_dataset(a.data, seed, m.height, m.width);
}

// CV_32FC3 RGB (any size) -> planes [3,H,W] at the model's size.
static std::vector<float> to_planes(const cv::Mat& rgb, int H, int W) {
  cv::Mat r;
  cv::resize(rgb, r, cv::Size(W, H), 0, 0, cv::INTER_AREA);
  std::vector<float> p(static_cast<size_t>(3) * H * W);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const cv::Vec3f v = r.at<cv::Vec3f>(y, x);
      for (int c = 0; c < 3; ++c) p[(static_cast<size_t>(c) * H + y) * W + x] = v[c];
    }
  return p;
}

struct EvalOutcome {
  eval::DepthEvalResult depth, flat;
  std::vector<eval::OdometryEvalResult> pose;
  double pose_init_ate = 0;
  double pose_network_ate = -1;  // with BA: the trained pose network alone
  std::vector<eval::ReportFrame> frames;
};

// K0: the sequence's camera at its own image size (the BA layer needs it at the model's).
static eval::PosePredictor pose_predictor(model::PoseInference& net, const model::ModelConfig& m, const Eigen::Matrix3d& K0) {
  return [&net, m, K0](const std::vector<cv::Mat>& frames) {
    std::vector<std::pair<std::vector<float>, std::vector<float>>> pairs;
    std::vector<float> K;
    for (size_t i = 0; i + 1 < frames.size(); ++i) {
      pairs.push_back({to_planes(frames[i], m.height, m.width), to_planes(frames[i + 1], m.height, m.width)});
      const Eigen::Matrix3d k = data::scale_intrinsics(K0, static_cast<double>(m.width) / frames[i].cols,
                                                       static_cast<double>(m.height) / frames[i].rows);
      for (int e = 0; e < 9; ++e) K.push_back(static_cast<float>(k(e / 3, e % 3)));
    }
    auto T = net.run(pairs, K);
    // T_i maps camera-i points to camera i+1: X_{i+1} = T_i X_i, so camera i+1 to the first
    // camera is P_{i+1} = P_i T_i^-1.
    std::vector<Eigen::Matrix4d> poses = {Eigen::Matrix4d::Identity()};
    for (auto& t : T) {
      Eigen::Matrix4d M;
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) M(r, c) = t[r * 4 + c];
      M.row(3) << 0, 0, 0, 1;
      poses.push_back(poses.back() * M.inverse());
    }
    return poses;
  };
}

// The model's poses (with BA in the config: the BA layer's refinement of the pose network's);
// network_only: the pose network's alone.
static double evaluate_pose_only(Device& dev, graph::ParamStore& params, model::ModelConfig m,
                                 const data::GeneratedDataset& ds, bool progress, std::vector<eval::OdometryEvalResult>* out,
                                 bool network_only = false) {
  if (network_only) m.ba = model::BAMode::Off;
  model::PoseInference net(dev, params, m, 4);
  eval::PoseEvalOptions po;
  po.progress = progress;
  double sum = 0;
  for (auto& seq : ds.odometry_sequences) {
    const auto calib = data::read_odometry_calib((fs::path(ds.odometry_root) / "sequences" / seq).string());
    const Eigen::Matrix3d K0 = calib.P[2].block<3, 3>(0, 0);
    auto r = eval::evaluate_pose_odometry(ds.odometry_root, seq, pose_predictor(net, m, K0), po);
    sum += r.ate.mean;
    if (out) out->push_back(std::move(r));
  }
  return ds.odometry_sequences.empty() ? 0 : sum / ds.odometry_sequences.size();
}

static fs::path options_path(const Args& a) { return fs::path(a.run) / "options.txt"; }

// Training: the run's options, one "flag value" per line (written to a temporary file, renamed).
static void save_run_options(const Args& a) {
  fs::create_directories(a.run);
  const fs::path p = options_path(a), tmp = p.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    for (auto& [f, v] : a.run_options) out << f << " " << v << "\n";
    if (!out) fail("cannot write ", tmp.string());
  }
  fs::rename(tmp, p);
}

// Eval, infer, resume: the saved options first, then the command line's, which win.
static Args with_saved_options(int argc, char** argv, const Args& a) {
  const fs::path p = options_path(a);
  std::ifstream in(p);
  if (!in) return a;
  std::vector<std::string> args{argv[0]};
  int first = 1;
  if (argc > 1 && argv[1][0] != '-') {
    args.push_back(argv[1]);
    first = 2;
  }
  std::string line, shown;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.empty()) continue;
    const size_t sp = line.find(' ');
    const std::string f = line.substr(0, sp);
    if (sp == std::string::npos || std::find(kRunFlags.begin(), kRunFlags.end(), f) == kRunFlags.end())
      fail(p.string(), " line ", n, ": expected '<option> <value>' with one of the run's options, got '", line, "'");
    const bool overridden = std::any_of(a.run_options.begin(), a.run_options.end(), [&](auto& o) { return o.first == f; });
    if (overridden) continue;
    args.push_back(f);
    args.push_back(line.substr(sp + 1));
    shown += " " + f + " " + line.substr(sp + 1);
  }
  if (shown.empty()) return a;
  std::fprintf(stderr, "vkdba: the run's options (%s):%s\n", p.string().c_str(), shown.c_str());
  for (int i = first; i < argc; ++i) args.push_back(argv[i]);
  std::vector<char*> av;
  for (auto& s : args) av.push_back(s.data());
  return parse(static_cast<int>(av.size()), av.data());
}

// The model's depth for one image at the model's size; with post_process, Monodepth's flip average.
static cv::Mat predict_depth(model::DepthInference& net, const model::ModelConfig& m, const cv::Mat& rgb, bool post_process) {
  auto d = net.run({to_planes(rgb, m.height, m.width)});
  cv::Mat depth = cv::Mat(m.height, m.width, CV_32F, d[0].data()).clone();
  if (!post_process) return depth;
  cv::Mat mirrored;
  cv::flip(rgb, mirrored, 1);
  auto f = net.run({to_planes(mirrored, m.height, m.width)});
  return eval::flip_post_process(depth, cv::Mat(m.height, m.width, CV_32F, f[0].data()));
}

static EvalOutcome evaluate(Device& dev, graph::ParamStore& params, const model::ModelConfig& m,
                            const data::GeneratedDataset& ds, const Args& a) {
  EvalOutcome e;
  model::DepthInference net(dev, params, m, 1, a.depth_head);
  eval::SplitEvalOptions so;
  so.max_images = a.max_images;
  so.progress = a.progress;
  so.on_frame = [&](int64_t i, const cv::Mat& rgb, const cv::Mat& gt, const cv::Mat& pred) {
    if (i < 4) e.frames.push_back({"test_" + std::to_string(i), rgb.clone(), gt.clone(), pred.clone(), "", "", ""});
  };
  eval::DepthPredictor predict = [&](const cv::Mat& rgb) { return predict_depth(net, m, rgb, a.post_process); };
  const std::string split = a.test_split.empty() ? ds.test_split : a.test_split;
  e.depth = eval::evaluate_depth_split(ds.root, split, predict, so);
  // The baseline the model must beat: a flat depth map (after the same median scaling).
  so.on_frame = nullptr;
  so.progress = false;
  e.flat = eval::evaluate_depth_split(ds.root, split,
                                      [&](const cv::Mat&) { return cv::Mat(m.height, m.width, CV_32F, cv::Scalar(10.0f)); }, so);
  evaluate_pose_only(dev, params, m, ds, a.progress, &e.pose);
  if (m.ba != model::BAMode::Off) e.pose_network_ate = evaluate_pose_only(dev, params, m, ds, false, nullptr, true);
  return e;
}

// The generator's split paths already include the dataset root.
static std::string split_path(const data::GeneratedDataset&, const std::string& s) { return s; }

// Whether eval and infer use the weights' moving average (trained with --ema) or the last step's.
static bool use_average(const Args& a) {
  if (a.eval_weights.empty()) return a.ema > 0;
  const bool avg = choice("--eval-weights", a.eval_weights, std::array{"last", "ema"}) == 1;
  if (avg && a.ema <= 0) fail("--eval-weights ema needs a run trained with --ema");
  return avg;
}

static int run(const Args& a) {
  Device dev;
  const model::ModelConfig m = model_config(a);
  const bool average = use_average(a);
  if (a.command == "infer") {
    if (a.inputs.empty() || a.out.empty()) fail("infer needs --out DIR and at least one input path");
    graph::ParamStore params;
    model::register_parameters(params, m);
    params.allocate(dev);
    train::load_weights((fs::path(a.run) / "checkpoint.safetensors").string(), params, m.to_metadata(), average);
    model::DepthInference net(dev, params, m, 1, a.depth_head);
    eval::InferOptions io;
    io.out_dir = a.out;
    io.batch_size = 1;
    io.progress = a.progress;
    auto st = eval::run_inference(a.inputs, eval::batch_of([&](const cv::Mat& rgb) {
      const cv::Mat out = predict_depth(net, m, rgb, a.post_process);
      cv::Mat r;
      cv::resize(out, r, rgb.size(), 0, 0, cv::INTER_LINEAR);
      return r;
    }), io);
    std::cout << "wrote " << st.written.size() << " files for " << st.frames << " frames into " << a.out << "\n";
    return 0;
  }

  const data::GeneratedDataset ds = dataset(a, m);
  fs::create_directories(a.run);
  double init_ate = -1, init_model_ate = -1;
  train::TrainSummary sum;
  std::unique_ptr<train::Trainer> trainer;
  if (a.command == "all" || a.command == "train") {
    train::TrainConfig tc;
    tc.model = m;
    tc.run_dir = a.run;
    tc.data.root = ds.root;
    tc.data.split_file = split_path(ds, ds.train_split);
    tc.data.frame_stride = a.frame_stride;
    tc.val_split = split_path(ds, ds.val_split);
    tc.steps = a.steps;
    tc.minutes = a.minutes;
    tc.epochs = a.epochs;
    // The cpu preset's 1000 steps learn depth faster at twice Monodepth2's rate: over three seeds
    // 0.225 / 0.236 / 0.250 against 0.239 / 0.239 / 0.247 at 2e-4 (docs/results.md, session 9).
    tc.lr = static_cast<float>(a.lr > 0 ? a.lr : a.preset == "cpu" ? 4e-4 : 2e-4);
    tc.lr_step_epochs = a.lr_step_epochs;
    tc.lr_step_factor = static_cast<float>(a.lr_step_factor);
    tc.pose_lr_scale = static_cast<float>(a.pose_lr_scale);
    tc.ema_decay = a.ema;
    tc.seed = a.seed;
    tc.resume = a.resume;
    tc.checkpoint_every = a.checkpoint_every;
    tc.picture_every = a.picture_every;
    tc.val_every = a.val_every;
    tc.profile_step = a.profile_step;
    tc.check_every_op = a.check_ops;
    tc.progress = a.progress;
    // The run's options are saved once training starts: with --resume, the merged ones (the
    // saved, then the command line's) and only after the checkpoint was accepted, so a later
    // eval or resume sees e.g. a longer --epochs and a refused resume changes nothing.
    tc.on_started = [&a] { save_run_options(a); };
    trainer = std::make_unique<train::Trainer>(dev, tc);
    if (a.command == "all" && !a.resume) {
      // The baseline of the issue: the pose network at initialisation; with BA also the model
      // at initialisation (the layer aligns features of the untrained encoder).
      init_ate = evaluate_pose_only(dev, trainer->params(), m, ds, false, nullptr, true);
      if (m.ba != model::BAMode::Off) init_model_ate = evaluate_pose_only(dev, trainer->params(), m, ds, false, nullptr);
    }
    sum = trainer->run();
    std::printf("trained %lld steps (%lld in this run, %.1f s, %.0f ms/step); %s\n", static_cast<long long>(sum.steps),
                static_cast<long long>(sum.steps_this_run), sum.seconds, sum.mean_step_ms, sum.memory_summary.c_str());
    std::printf("checkpoint: %s\n", sum.checkpoint.c_str());
    if (a.command == "train") return 0;
  }
  graph::ParamStore own;
  // After training, the trainer's parameters are the last step's; the average is read back from
  // the checkpoint just written.
  graph::ParamStore* params = trainer && !average ? &trainer->params() : &own;
  if (params == &own) {
    model::register_parameters(own, m);
    own.allocate(dev);
    train::load_weights((fs::path(a.run) / "checkpoint.safetensors").string(), own, m.to_metadata(), average);
  }
  EvalOutcome e = evaluate(dev, *params, m, ds, a);
  nlohmann::json ej = eval::eval_json(&e.depth, e.pose);
  ej["flat_baseline"] = eval::to_json(e.flat);
  if (init_ate >= 0) ej["pose_init_ate"] = init_ate;
  if (init_model_ate >= 0) ej["pose_init_ate_with_ba"] = init_model_ate;
  if (e.pose_network_ate >= 0) ej["pose_network_ate"] = e.pose_network_ate;
  ej["config"] = m.to_metadata();
  if (a.depth_head != 0) ej["depth_head"] = a.depth_head;
  if (a.post_process) ej["post_process"] = true;
  if (a.ema > 0) ej["weights"] = average ? "ema" : "last";
  if (sum.steps > 0) {
    ej["train"] = {{"steps", sum.steps}, {"mean_step_ms", sum.mean_step_ms},
                   {"peak_activation_bytes", sum.peak_activation_bytes}, {"param_bytes", sum.param_bytes}};
  }
  eval::write_eval_json((fs::path(a.run) / "eval.json").string(), ej);
  std::printf("depth abs_rel %.4f (flat depth map: %.4f), a1 %.3f%s%s\n", e.depth.mean.abs_rel, e.flat.mean.abs_rel,
              e.depth.mean.a1, a.depth_head ? (" (disparity head " + std::to_string(a.depth_head) + ")").c_str() : "",
              a.post_process ? " (flip post-processing)" : "");
  for (auto& p : e.pose)
    std::printf("pose ATE on sequence %s: %.4f +- %.4f%s%s\n", p.sequence.c_str(), p.ate.mean, p.ate.std,
                m.ba != model::BAMode::Off ? " (BA-refined)" : "",
                init_ate >= 0 ? (" (pose network at initialisation: " + std::to_string(init_ate) + ")").c_str() : "");
  if (e.pose_network_ate >= 0) std::printf("pose ATE, pose network alone: %.4f\n", e.pose_network_ate);
  if (init_model_ate >= 0) std::printf("pose ATE, model with BA at initialisation: %.4f\n", init_model_ate);
  if (a.ema > 0) std::printf("weights: %s\n", average ? "the moving average (--ema)" : "the last step's");

  eval::ReportInputs ri;
  ri.title = "vkdba " + m.preset + " preset, BA " + model::ba_mode_name(m.ba);
  ri.run_dir = a.run;
  ri.log_path = (fs::path(a.run) / "log.jsonl").string();
  ri.eval = ej;
  ri.frames = e.frames;
  if (!e.pose.empty()) {
    ri.gt_trajectory = e.pose[0].gt_trajectory;
    ri.pred_trajectory = e.pose[0].pred_trajectory;
  }
  auto ro = eval::write_report(ri, a.run);
  std::printf("report: %s\n", ro.markdown.c_str());
  return 0;
}

int main(int argc, char** argv) {
  try {
    Args a = parse(argc, argv);
    if (a.command == "eval" || a.command == "infer" || a.resume) a = with_saved_options(argc, argv, a);
    return run(a);
  } catch (const Error& e) {
    std::fprintf(stderr, "vkdba: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vkdba: %s\n", e.what());
    return 1;
  }
}
