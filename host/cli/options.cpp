#include "host/cli/options.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "host/common/error.h"

namespace vkdba::cli {

namespace fs = std::filesystem;
using model::ModelConfig;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// As a person writes it: most values are floats, whose 9 digits would show rounding noise.
std::string num(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

template <class Names>
std::vector<std::string> names(const Names& n) {
  return std::vector<std::string>(n.begin(), n.end());
}

// Row builders: the kind and range of a value in one short call.
Check integer(int64_t min, int64_t max) { return {Kind::Integer, double(min), double(max)}; }
Check number(double min, double max, bool open_min = false, bool open_max = false) {
  Check c{Kind::Number, min, max};
  c.open_min = open_min;
  c.open_max = open_max;
  return c;
}
Check positive() { return number(0, kInf, true, true); }
Check non_negative() { return number(0, kInf, false, true); }
Check one_of(std::vector<std::string> choices) {
  Check c{Kind::Choice};
  c.choices = std::move(choices);
  return c;
}
Check text() { return {Kind::Name}; }
Check flag() { return {Kind::Flag}; }

// The scalars of ModelConfig are floats: a value is rounded once, here, as before.
float f32(double v) { return static_cast<float>(v); }

std::string widths_text(const std::array<int, 5>& ch) {
  std::string s;
  for (int c : ch) s += (s.empty() ? "" : ",") + std::to_string(c);
  return s;
}

// Where the run and its data live, the BA layer, the schedule.
std::vector<Option> run_rows() {
  using S = Settings;
  using V = Value;
  const auto onoff = std::vector<std::string>{"off", "on"};
  // The run's options (saved = true) define its model, data and schedule: eval, infer and
  // --resume read them from options.txt, so they need only --run.
  return {
      {"--run", "DIR", "run folder: checkpoint, log.jsonl, pictures, report (default runs/<preset>-ba-<mode>)", text(),
       false, "", [](S& s, const V& v) { s.run = v.text; }, [](const S&) { return std::string(); }},
      {"--data", "DIR", "dataset root; generated there when it holds no dataset", text(), true, "",
       [](S& s, const V& v) { s.data = v.text; }, [](const S& s) { return s.data; }},
      {"--dataset", "KIND",
       "generated (written into --data when it holds none), or a dataset on disk at --data: kitti (KITTI raw), "
       "odometry (KITTI odometry), cityscapes (leftImg8bit_sequence and camera)",
       one_of({"generated", "kitti", "odometry", "cityscapes"}), true, "", [](S& s, const V& v) { s.dataset = v.text; },
       [](const S& s) { return s.dataset; }},
      {"--split", "NAME|DIR|FILE",
       "train: a shipped split (eigen_zhou; odom with --dataset odometry), a folder with train_files.txt and val_files.txt, or a "
       "list; eval: a folder's test_files.txt or a test list (kitti default: eigen_zhou to train, eigen to test)",
       text(), true, "", [](S& s, const V& v) { s.split = v.text; }, [](const S& s) { return s.split; }},
      {"--sequences", "A,B", "odometry sequences: eval's (default 09,10) or, with --dataset odometry, train's (00-08)",
       text(), true, "", [](S& s, const V& v) { s.sequences = v.text; }, [](const S& s) { return s.sequences; }},
      {"--static-filter", "on|off",
       "drop frames with mean optical flow under 1 pixel before forming snippets (default: on for the generated "
       "data, off for the shipped splits, which are filtered already)",
       one_of({"off", "on"}), true, "", [](S& s, const V& v) { s.static_filter = v.text; },
       [](const S& s) { return s.static_filter; }},
      {"--skip-missing", "", "train on the split's entries whose frames are all there (and say how many were left out)",
       flag(), true, "", [](S& s, const V&) { s.skip_missing = true; }, [](const S&) { return std::string(); }},
      {"--preset", "NAME", "model size and input size (cpu: 64x192, paper: 192x640, tiny: for tests)",
       one_of({"cpu", "paper", "tiny"}), true, "model.preset", [](S&, const V&) {},  // read first, by settings_from
       [](const S& s) { return s.train.model.preset; }},
      {"--ba", "MODE", "BA layer off (pose CNN only), on (the paper's, no prior), or on with the depth prior",
       one_of(names(model::kBAModeNames)), true, "model.ba",
       [](S& s, const V& v) { s.train.model.ba = static_cast<model::BAMode>(v.index); },
       [](const S& s) { return std::string(model::ba_mode_name(s.train.model.ba)); }},
      {"--prior-weight", "X", "mu of the depth prior with --ba prior", non_negative(), true, "model.ba.prior_weight",
       [](S& s, const V& v) { s.train.model.prior_weight = v.number; }, [](const S& s) { return num(s.train.model.prior_weight); }},
      {"--ba-depth-gradient", "on|off",
       "off: the BA layer reads the CNN's depth as a constant (no gradient to the depth CNN through the layer; "
       "use with --synthesis-depth network|both)",
       one_of(onoff), true, "model.ba", [](S& s, const V& v) { s.train.model.ba_depth_gradient = v.index == 1; },
       [](const S& s) { return std::string(s.train.model.ba_depth_gradient ? "on" : "off"); }},
      {"--ba-iterations", "N", "BA (Levenberg-Marquardt) iterations per level", integer(1, 100), true,
       "model.ba.iterations", [](S& s, const V& v) { s.train.model.ba_options.iterations = static_cast<int>(v.integer); },
       [](const S& s) { return std::to_string(s.train.model.ba_options.iterations); }},
      {"--steps", "N", "stop after N steps in all (without it: at the end of the epochs)", integer(1, int64_t(1) << 40),
       false, "", [](S& s, const V& v) { s.train.steps = v.integer; },
       [](const S& s) { return s.train.steps > 0 ? std::to_string(s.train.steps) : std::string(); }},
      {"--minutes", "M", "stop after M minutes of training in this run (default: no limit)", number(0, 1e7, true),
       false, "", [](S& s, const V& v) { s.train.minutes = v.number; }, [](const S&) { return std::string(); }},
      {"--epochs", "N", "stop after N epochs (Monodepth2's 20; the cpu preset's 5 are 1415 steps on its default data)", integer(1, 100000),
       true, "", [](S& s, const V& v) { s.train.epochs = static_cast<int>(v.integer); },
       [](const S& s) { return std::to_string(s.train.epochs); }},
      {"--batch", "N", "batch size (of each rank, with several: mpirun -np N)", integer(1, 1024), true, "model.batch",
       [](S& s, const V& v) { s.train.model.batch = static_cast<int>(v.integer); },
       [](const S& s) { return std::to_string(s.train.model.batch); }},
      {"--sync-bn-stats", "off|on",
       "with several ranks: average the batch-norm running statistics over the ranks after every step (off: each "
       "rank keeps its own and the checkpoint holds rank 0's; the forward's batch statistics are per rank either way)",
       one_of(onoff), true, "", [](S& s, const V& v) { s.train.sync_bn_stats = v.index == 1; },
       [](const S& s) { return std::string(s.train.sync_bn_stats ? "on" : "off"); }},
      {"--lr", "X", "Adam learning rate (Monodepth2's 2e-4; the cpu preset's short runs learn faster at 4e-4)",
       positive(), true, "", [](S& s, const V& v) { s.train.lr = f32(v.number); }, [](const S& s) { return num(s.train.lr); }},
      {"--lr-step-epochs", "N", "multiply the learning rate by --lr-step-factor every N epochs (Monodepth2's 15; 0: off)",
       integer(0, 100000), true, "", [](S& s, const V& v) { s.train.lr_step_epochs = static_cast<int>(v.integer); },
       [](const S& s) { return std::to_string(s.train.lr_step_epochs); }},
      {"--lr-step-factor", "X", "the learning rate's step factor", number(0, 1, true), true, "",
       [](S& s, const V& v) { s.train.lr_step_factor = f32(v.number); }, [](const S& s) { return num(s.train.lr_step_factor); }},
      {"--pose-lr-scale", "X", "the pose networks' learning rate is lr times X", non_negative(), true, "",
       [](S& s, const V& v) { s.train.pose_lr_scale = f32(v.number); }, [](const S& s) { return num(s.train.pose_lr_scale); }},
      {"--max-depth", "X", "depth of disparity 0 (Monodepth2's)", positive(), true, "model.depth_range",
       [](S& s, const V& v) { s.train.model.max_depth = f32(v.number); }, [](const S& s) { return num(s.train.model.max_depth); }},
  };
}

// The loss, the networks and the weights.
std::vector<Option> loss_rows() {
  using S = Settings;
  using V = Value;
  const auto onoff = std::vector<std::string>{"off", "on"};
  return {
      {"--synthesis-depth", "WHICH", "depth the scale-0 view synthesis uses with BA",
       one_of(names(model::kSynthesisDepthNames)), true, "model.synthesis_depth",
       [](S& s, const V& v) { s.train.model.synthesis = static_cast<model::SynthesisDepth>(v.index); },
       [](const S& s) { return std::string(model::synthesis_depth_name(s.train.model.synthesis)); }},
      {"--smoothness-order", "1|2", "edge-aware smoothness of first (Monodepth2) or second differences", integer(1, 2),
       true, "model.smoothness_order", [](S& s, const V& v) { s.train.model.smoothness_order = static_cast<int>(v.integer); },
       [](const S& s) { return std::to_string(s.train.model.smoothness_order); }},
      {"--smoothness-weight", "X", "base weight of the smoothness term (Monodepth2's)", non_negative(), true,
       "model.smoothness_weight", [](S& s, const V& v) { s.train.model.smoothness_weight = f32(v.number); },
       [](const S& s) { return num(s.train.model.smoothness_weight); }},
      {"--automask", "on|off",
       "Monodepth2's auto-masking: a pixel the unwarped source matches better than every warped one drops out of "
       "the photometric term",
       one_of(onoff), true, "model.photometric", [](S& s, const V& v) { s.train.model.photometric.automask = v.index == 1; },
       [](const S& s) { return std::string(s.train.model.photometric.automask ? "on" : "off"); }},
      {"--loss-resolution", "input|scale",
       "the photometric term of scales 1-3 at the input size from the upsampled disparity (Monodepth2's) or at "
       "each scale's own size on downsampled images (Monodepth's, SfMLearner's)",
       one_of({"input", "scale"}), true, "model.scales",
       [](S& s, const V& v) { s.train.model.loss_at_scale_resolution = v.index == 1; },
       [](const S& s) { return std::string(s.train.model.loss_at_scale_resolution ? "scale" : "input"); }},
      {"--init-depth", "X",
       "depth the disparity heads start at (-1: sqrt(min * max depth); 0: Monodepth2's random bias)",
       number(-1, kInf, false, true), true, "model.init_depth",
       [](S& s, const V& v) { s.train.model.init_depth = f32(v.number); }, [](const S& s) { return num(s.train.model.init_depth); }},
      {"--depth-norm", "HOW", "what BA and the warp see: depth / its mean, disparity / its mean, or raw depth",
       one_of(names(model::kDepthNormNames)), true, "model.depth_norm",
       [](S& s, const V& v) { s.train.model.depth_norm = static_cast<model::DepthNorm>(v.index); },
       [](const S& s) { return std::string(model::depth_norm_name(s.train.model.depth_norm)); }},
      {"--translation-scale", "X", "t = X v for the pose network's 6-vector v (rotation stays 0.01 w)", positive(), true,
       "model.translation_scale", [](S& s, const V& v) { s.train.model.translation_scale = f32(v.number); },
       [](const S& s) { return num(s.train.model.translation_scale); }},
      {"--seed", "N", "seed of initialisation, data order and augmentation", integer(0, int64_t(1) << 53), true,
       "train.seed",
       [](S& s, const V& v) {
         s.train.seed = static_cast<uint64_t>(v.integer);
         s.train.model.seed = s.train.seed;
       },
       [](const S& s) { return std::to_string(s.train.seed); }},
      {"--frame-stride", "N", "frames between a snippet's neighbours", integer(1, 1000), true, "",
       [](S& s, const V& v) { s.train.data.frame_stride = static_cast<int>(v.integer); },
       [](const S& s) { return std::to_string(s.train.data.frame_stride); }},
      {"--world", "varied|classic",
       "the generated streets: varied (street classes, junctions, squares, hills, camera mounts per drive) or the "
       "classic single street",
       one_of({"varied", "classic"}), true, "", [](S& s, const V& v) { s.world = v.text; },
       [](const S& s) { return s.world; }},
      {"--train-drives", "N", "training drives of the generated dataset (each its own street; default: the default dataset's)",
       integer(1, 1000), true, "", [](S& s, const V& v) { s.train_drives = static_cast<int>(v.integer); },
       [](const S& s) { return s.train_drives ? std::to_string(s.train_drives) : std::string(); }},
      {"--drive-frames", "N", "frames of each generated training drive (default: the default dataset's)", integer(3, 100000),
       true, "", [](S& s, const V& v) { s.drive_frames = static_cast<int>(v.integer); },
       [](const S& s) { return s.drive_frames ? std::to_string(s.drive_frames) : std::string(); }},
      {"--data-seed", "N", "seed of the generated dataset (default: --seed)", integer(0, int64_t(1) << 53), true, "",
       [](S& s, const V& v) { s.data_seed = static_cast<uint64_t>(v.integer); }, [](const S&) { return std::string(); }},
      {"--disp-heads", "KIND",
       "Monodepth2's independent disparity heads, or each finer head a correction to the upsampled coarser one",
       one_of({"independent", "residual"}), true, "model.decoder",
       [](S& s, const V& v) { s.train.model.decoder.residual_heads = v.index == 1; },
       [](const S& s) { return std::string(s.train.model.decoder.residual_heads ? "residual" : "independent"); }},
      {"--decoder-channels", "A,B,C,D,E", "depth-decoder widths from the finest scale to the coarsest",
       [] {
         Check c{Kind::Widths, 1, 4096};
         c.widths = 5;
         return c;
       }(),
       true, "model.decoder", [](S& s, const V& v) { std::copy(v.widths.begin(), v.widths.end(), s.train.model.decoder.ch.begin()); },
       [](const S& s) { return widths_text(s.train.model.decoder.ch); }},
      {"--decoder-bn", "on|off", "batch norm after each depth-decoder conv but the heads (Monodepth2: off)", one_of(onoff),
       true, "model.decoder", [](S& s, const V& v) { s.train.model.decoder.batchnorm = v.index == 1; },
       [](const S& s) { return std::string(s.train.model.decoder.batchnorm ? "on" : "off"); }},
      {"--ema", "X",
       "keep an exponential moving average of the weights with decay X (0: none); eval, infer and the report then "
       "use the average",
       number(0, 1, false, true), true, "train.ema_decay", [](S& s, const V& v) { s.train.ema_decay = v.number; },
       [](const S& s) { return num(s.train.ema_decay); }},
      {"--pretrained", "FILE",
       "start both encoders from a torchvision ResNet-18 (safetensors; tools/torch_to_safetensors.py converts a "
       ".pth); the input normalisation then defaults to imagenet",
       text(), true, "", [](S& s, const V& v) { s.pretrained = v.text; }, [](const S& s) { return s.pretrained; }},
      {"--input-norm", "monodepth2|imagenet",
       "the images' normalisation: Monodepth2's (x - 0.45) / 0.225, or ImageNet's per-channel statistics (what "
       "pretrained weights were trained with)",
       one_of(names(model::kInputNormNames)), true, "model.encoder",
       [](S& s, const V& v) { s.train.model.input_norm = static_cast<model::InputNorm>(v.index); },
       [](const S& s) { return std::string(model::input_norm_name(s.train.model.input_norm)); }},
  };
}

// This command's own: eval, checkpoints, pictures, debugging (not saved with the run).
std::vector<Option> command_rows() {
  using S = Settings;
  using V = Value;
  const auto onoff = std::vector<std::string>{"off", "on"};
  return {
      {"--eval-weights", "ema|last", "eval/infer: the moving average (default when trained with --ema) or the last step's",
       one_of({"last", "ema"}), false, "", [](S& s, const V& v) { s.eval_weights = v.text; }, [](const S&) { return std::string(); }},
      {"--resume", "", "continue from the run's checkpoint", flag(), false, "",
       [](S& s, const V&) { s.train.resume = true; }, [](const S&) { return std::string(); }},
      {"--checkpoint-every", "N", "steps between checkpoints (0: only at the end)", integer(0, 1 << 30), false, "",
       [](S& s, const V& v) { s.train.checkpoint_every = static_cast<int>(v.integer); },
       [](const S& s) { return std::to_string(s.train.checkpoint_every); }},
      {"--picture-every", "N", "steps between pictures (0: none)", integer(0, 1 << 30), false, "",
       [](S& s, const V& v) { s.train.picture_every = static_cast<int>(v.integer); },
       [](const S& s) { return std::to_string(s.train.picture_every); }},
      {"--val-every", "N", "steps between validation losses (0: none)", integer(0, 1 << 30), false, "",
       [](S& s, const V& v) { s.train.val_every = static_cast<int>(v.integer); },
       [](const S& s) { return std::to_string(s.train.val_every); }},
      {"--profile-step", "N", "write a per-kernel table and Chrome trace of step N into the run folder",
       integer(1, int64_t(1) << 40), false, "", [](S& s, const V& v) { s.train.profile_step = v.integer; },
       [](const S&) { return std::string(); }},
      {"--dump-batches", "DIR",
       "write the starting weights and every step's batch (images, augmented images, K) into DIR, for a peer "
       "implementation to train on (tools/peer_train_torch.py; 3.5 MB a step at 64x192, the first 29 MB with its gradient)",
       text(), false, "", [](S& s, const V& v) { s.train.dump_batches = v.text; }, [](const S&) { return std::string(); }},
      {"--replay-step", "on|off", "record the step's forward and backward once and resubmit it every step",
       one_of(onoff), false, "", [](S& s, const V& v) { s.train.replay_step = v.index == 1; },
       [](const S& s) { return std::string(s.train.replay_step ? "on" : "off"); }},
      {"--check-ops", "", "check every op's output for NaN/Inf each step (slow; for debugging)", flag(), false, "",
       [](S& s, const V&) { s.train.check_every_op = true; }, [](const S&) { return std::string(); }},
      {"--max-images", "N", "evaluate only the first N test images", integer(1, int64_t(1) << 40), false, "",
       [](S& s, const V& v) { s.max_images = v.integer; }, [](const S&) { return std::string(); }},
      {"--test-split", "FILE", "evaluate depth on this split list (default: the dataset's test_files.txt)", text(), false,
       "", [](S& s, const V& v) { s.test_split = v.text; }, [](const S&) { return std::string(); }},
      {"--depth-head", "N",
       "eval/infer: depth from disparity head N, upsampled (0: the model's output; 1-3 are the coarser heads: a "
       "diagnostic of which head learns)",
       integer(0, 3), false, "", [](S& s, const V& v) { s.depth_head = static_cast<int>(v.integer); },
       [](const S& s) { return std::to_string(s.depth_head); }},
      {"--post-process", "",
       "eval/infer: Monodepth's flip post-processing (the mean disparity of the image's and the mirrored image's "
       "predictions)",
       flag(), false, "", [](S& s, const V&) { s.post_process = true; }, [](const S&) { return std::string(); }},
      {"--loader-threads", "N",
       "threads that decode, resize and augment snippets ahead of the step (one core: about 20 snippets/s at 192x640 "
       "from KITTI's PNGs)",
       integer(1, 256), false, "", [](S& s, const V& v) { s.train.data.threads = static_cast<int>(v.integer); },
       [](const S& s) { return std::to_string(s.train.data.threads); }},
      {"--no-median-scaling", "", "eval: no per-image median scaling of depth (for scale-aware models)", flag(), false,
       "", [](S& s, const V&) { s.median_scaling = false; }, [](const S&) { return std::string(); }},
      {"--cache", "DIR",
       "where split indexes, lidar ground truth and static-filter results are kept (default <run>/cache; never the "
       "dataset)",
       text(), false, "", [](S& s, const V& v) { s.cache = v.text; }, [](const S&) { return std::string(); }},
      {"--init", "RUN", "train: start from another run's weights (its model must be this one)", text(), false, "",
       [](S& s, const V& v) { s.init = v.text; }, [](const S&) { return std::string(); }},
      {"--save", "LIST", "infer: what to write per image, from npy (float32 depth), png16 (depth * 256), color", text(),
       false, "", [](S& s, const V& v) { s.save = v.text; }, [](const S& s) { return s.save; }},
      {"--out", "DIR", "output folder (infer)", text(), false, "", [](S& s, const V& v) { s.out = v.text; },
       [](const S&) { return std::string(); }},
      {"--no-progress", "", "no progress bars", flag(), false, "", [](S& s, const V&) { s.train.progress = false; },
       [](const S&) { return std::string(); }},
  };
}

std::vector<Option> make_table() {
  std::vector<Option> t = run_rows();
  for (auto rows : {loss_rows(), command_rows()}) t.insert(t.end(), rows.begin(), rows.end());
  return t;
}

std::string range_text(const Check& c) {
  auto bound = [&](double v) { return c.kind == Kind::Integer ? std::to_string(static_cast<int64_t>(v)) : num(v); };
  const bool lo = std::isfinite(c.min), hi = std::isfinite(c.max);
  if (lo && hi && !c.open_min && !c.open_max) return "from " + bound(c.min) + " to " + bound(c.max);
  std::string s;
  if (lo) s += (c.open_min ? "> " : ">= ") + bound(c.min);
  if (lo && hi) s += " and ";
  if (hi) s += (c.open_max ? "< " : "<= ") + bound(c.max);
  return s;
}

bool in_range(double v, const Check& c) {
  if (c.open_min ? !(v > c.min) : !(v >= c.min)) return false;
  if (std::isinf(v) && c.allow_inf) return true;
  return c.open_max ? v < c.max : v <= c.max;
}

}  // namespace

int64_t parse_integer(const std::string& flag, const std::string& t, int64_t min, int64_t max) {
  int64_t v = 0;
  const char* end = t.data() + t.size();
  const auto r = std::from_chars(t.data(), end, v);
  if (r.ec == std::errc::result_out_of_range || (r.ec == std::errc() && r.ptr == end && (v < min || v > max)))
    fail(flag, " takes an integer from ", min, " to ", max, ", not '", t, "'");
  if (t.empty() || r.ec != std::errc() || r.ptr != end) fail(flag, " takes an integer, not '", t, "'");
  return v;
}

double parse_number(const std::string& flag, const std::string& t, const Check& c) {
  char* end = nullptr;
  const double v = t.empty() || std::isspace(static_cast<unsigned char>(t[0])) ? NAN : std::strtod(t.c_str(), &end);
  if (!end || *end != 0 || std::isnan(v) || (std::isinf(v) && !c.allow_inf))
    fail(flag, " takes a ", c.allow_inf ? "number" : "finite number", ", not '", t, "'");
  if (!in_range(v, c)) fail(flag, " takes a number ", range_text(c), ", not '", t, "'");
  return v;
}

Value check_value(const Option& o, const std::string& t) {
  Value v;
  v.text = t;
  const Check& c = o.check;
  switch (c.kind) {
    case Kind::Integer:
      v.integer = parse_integer(o.flag, t, static_cast<int64_t>(c.min), static_cast<int64_t>(c.max));
      v.number = static_cast<double>(v.integer);
      break;
    case Kind::Number:
      v.number = parse_number(o.flag, t, c);
      break;
    case Kind::Choice: {
      std::vector<const char*> n;
      for (auto& s : c.choices) n.push_back(s.c_str());
      v.index = choice(o.flag, t, n);
      break;
    }
    case Kind::Widths: {
      std::stringstream ss(t);
      bool ok = !t.empty() && t.back() != ',';
      for (std::string item; ok && std::getline(ss, item, ',');) {
        int64_t w = 0;
        const auto r = std::from_chars(item.data(), item.data() + item.size(), w);
        ok = r.ec == std::errc() && r.ptr == item.data() + item.size() && w >= c.min && w <= c.max;
        v.widths.push_back(static_cast<int>(w));
      }
      if (!ok || static_cast<int>(v.widths.size()) != c.widths)
        fail(o.flag, " takes ", c.widths, " positive widths separated by commas (finest first, each up to ",
             static_cast<int64_t>(c.max), "), not '", t, "'");
      break;
    }
    case Kind::Name:
      if (t.empty()) fail(o.flag, " takes a non-empty value");
      break;
    case Kind::Flag:
      break;
  }
  return v;
}

const std::vector<Option>& options() {
  static const std::vector<Option> table = make_table();
  return table;
}

const Option* find_option(const std::string& flag) {
  for (const Option& o : options())
    if (o.flag == flag) return &o;
  return nullptr;
}

Settings preset_settings(const std::string& preset) {
  Settings s;
  s.train = train::preset_train_config(preset);
  return s;
}

Settings settings_from(const Given& given, const std::string& source, bool between_options) {
  auto value_of = [&](const std::string& flag) -> const std::string* {
    const std::string* v = nullptr;
    for (auto& [f, t] : given)
      if (f == flag) v = &t;
    return v;
  };
  const std::string* preset = value_of("--preset");
  try {
    if (preset) check_value(*find_option("--preset"), *preset);
    Settings s = preset_settings(preset ? *preset : "cpu");
    apply(given, s);
    // Pretrained weights were trained on ImageNet's statistics: their default normalisation.
    if (!s.pretrained.empty() && !value_of("--input-norm")) s.train.model.input_norm = model::InputNorm::ImageNet;
    const ModelConfig& m = s.train.model;
    if (s.run.empty()) s.run = "runs/" + m.preset + "-ba-" + model::ba_mode_name(m.ba);
    if (!between_options) return s;
    if (!m.ba_depth_gradient && m.synthesis == model::SynthesisDepth::Refined)
      fail("--ba-depth-gradient off with --synthesis-depth refined leaves the finest disparity head without a "
           "gradient: add --synthesis-depth network or both");
    if (s.eval_weights == "ema" && s.train.ema_decay <= 0) fail("--eval-weights ema needs a run trained with --ema");
    return s;
  } catch (const Error& e) {
    if (source.empty()) throw;
    fail(source, ": ", e.what());
  }
}

void apply(const Given& given, Settings& s) {
  for (auto& [f, t] : given)
    if (!find_option(f)) fail("unknown option '", f, "'");
  for (const Option& o : options())
    for (auto& [f, t] : given)
      if (f == o.flag) o.set(s, check_value(o, t));
}

Given saved_only(const Given& given) {
  Given out;
  for (auto& g : given)
    if (const Option* o = find_option(g.first); o && o->saved) out.push_back(g);
  return out;
}

std::string options_text(const Given& given) {
  std::string s;
  for (auto& [f, t] : saved_only(given)) s += f + " " + t + "\n";
  return s;
}

Given read_options_file(const std::string& path) {
  Given g;
  std::ifstream in(path);
  if (!in) return g;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.empty()) continue;
    const size_t sp = line.find(' ');
    const Option* o = find_option(line.substr(0, sp));
    if (sp == std::string::npos || !o || !o->saved)
      fail(path, " line ", n, ": expected '<option> <value>' with one of the run's options, got '", line, "'");
    g.push_back({o->flag, line.substr(sp + 1)});
  }
  if (in.bad()) fail("cannot read ", path);
  return g;
}

void write_options_file(const std::string& path, const Given& given) {
  const std::string tmp = path + ".tmp", body = options_text(given);
  {
    std::ofstream out(tmp, std::ios::trunc | std::ios::binary);
    out << body;
    out.flush();
    if (!out) fail("cannot write ", tmp);
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) fail("cannot rename ", tmp, " to ", path, ": ", ec.message());
}

Given merged(const Given& saved, const Given& command_line) {
  Given out;
  for (auto& g : saved)
    if (std::none_of(command_line.begin(), command_line.end(), [&](auto& c) { return c.first == g.first; })) out.push_back(g);
  out.insert(out.end(), command_line.begin(), command_line.end());
  // Table order, so options.txt lists them the same way whatever order they were given in.
  std::stable_sort(out.begin(), out.end(), [](auto& a, auto& b) { return find_option(a.first) < find_option(b.first); });
  return out;
}

Given without_saved(const Given& given, const Given& command_line, const std::vector<std::string>& flags) {
  Given out;
  for (auto& g : given) {
    const bool listed = std::find(flags.begin(), flags.end(), g.first) != flags.end();
    const bool here = std::any_of(command_line.begin(), command_line.end(), [&](auto& c) { return c.first == g.first; });
    if (!listed || here) out.push_back(g);
  }
  return out;
}

std::string metadata_hint(const std::string& message) {
  std::string flags;
  for (const Option& o : options())
    if (!o.metadata.empty() && message.find(" " + o.metadata + " = ") != std::string::npos)
      flags += (flags.empty() ? "" : ", ") + o.flag;
  return flags.empty() ? "" : " (set by " + flags + ")";
}

std::string help_of(const Option& o, const Settings* base) {
  std::string h = o.help;
  if (o.check.kind == Kind::Choice) {
    std::string list;
    for (auto& c : o.check.choices) list += (list.empty() ? "" : "|") + c;
    if (o.arg.find('|') == std::string::npos) h += " (" + list + ")";
  }
  if (base) {
    const std::string v = o.show(*base);
    return v.empty() ? h : h + " (default " + v + ")";
  }
  const std::string cpu = o.show(preset_settings("cpu")), paper = o.show(preset_settings("paper"));
  if (cpu.empty()) return h;
  if (cpu == paper || o.flag == "--preset") return h + " (default " + cpu + ")";
  return h + " (default: the preset's; cpu " + cpu + ", paper " + paper + ")";
}

}  // namespace vkdba::cli
