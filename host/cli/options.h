#pragma once
// The main command's options as one table. A row names a flag, its help, how its value is
// checked (an integer or a finite number in a range, one of a list of names, five widths),
// whether a run saves it in options.txt, the checkpoint metadata key it changes, and where it
// lands in the settings. The parser, --help, options.txt and the hints on a refused checkpoint
// all read the table; a default is never written in it: it is the settings' own value (the
// preset's for the model and the learning rate), which --help shows.
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "host/train/trainer.h"

namespace vkdba::cli {

// Everything the options set. train.model is the model: the preset's, then the options'.
struct Settings {
  std::string command = "all";
  train::TrainConfig train;
  std::string run;                  // empty: runs/<preset>-ba-<mode>
  std::string data = "runs/data";
  std::optional<uint64_t> data_seed;  // none: the --seed
  std::string out, test_split;
  std::string eval_weights;         // empty: the average if the run has one
  int64_t max_images = -1;          // -1: all
  int depth_head = 0;
  bool post_process = false;
  std::vector<std::string> inputs;  // infer's images, folders and videos
  std::string pretrained;           // a torchvision ResNet-18 to start both encoders from
  std::string world = "varied";     // the generated dataset's streets
  int train_drives = 0, drive_frames = 0;  // the generated training drives and their frames (0: the default's)
  // Which data: the generated dataset or one on disk (host/data/source.h), and its lists.
  std::string dataset = "generated";
  std::string split, sequences;     // "": the dataset's default
  std::string static_filter;        // "on" | "off" | "": the dataset's default
  bool skip_missing = false;
  std::string cache;                // "": <run>/cache
  std::string init;                 // a run whose weights a new training starts from
  bool median_scaling = true;
  std::string save = "npy,png16,color";  // infer's outputs
};

// The preset's model and schedule with every other setting at its default.
Settings preset_settings(const std::string& preset);

enum class Kind { Integer, Number, Name, Choice, Flag, Widths };

// How a value is checked. Integer and Number take [min, max], open at either end on request;
// a Number must be finite unless allow_inf (then +inf passes the range check).
struct Check {
  Kind kind = Kind::Name;
  double min = 0, max = 0;
  bool open_min = false, open_max = false, allow_inf = false;
  std::vector<std::string> choices;  // Choice
  int widths = 0;                    // Widths: how many
};

// A checked value: text as given, and the parsed form its kind has.
struct Value {
  std::string text;
  int64_t integer = 0;
  double number = 0;
  size_t index = 0;         // Choice: which of the choices
  std::vector<int> widths;  // Widths
};

struct Option {
  std::string flag, arg, help;  // arg: the value's name in --help ("N", "X", "DIR"); "" for a flag
  Check check;
  bool saved = false;           // the run's options.txt keeps it (it defines the run)
  std::string metadata;         // the checkpoint metadata key it changes ("" for none)
  std::function<void(Settings&, const Value&)> set;
  std::function<std::string(const Settings&)> show;  // the current value; "" where none is shown
};

const std::vector<Option>& options();
const Option* find_option(const std::string& flag);  // nullptr if none

// The checkers every option goes through; they fail naming the flag, the value and what it takes.
int64_t parse_integer(const std::string& flag, const std::string& text, int64_t min, int64_t max);
double parse_number(const std::string& flag, const std::string& text, const Check& c);
Value check_value(const Option& o, const std::string& text);

// Options as given: flag and text, in the order of the table.
using Given = std::vector<std::pair<std::string, std::string>>;

// The settings of these options: the preset's (--preset among them, else cpu), then each option
// checked and applied, then (with between_options) the checks that involve several options.
// Fails naming the flag and the value; `source` (e.g. "runs/x/options.txt") prefixes errors of
// values that came from a file.
Settings settings_from(const Given& given, const std::string& source = "", bool between_options = true);
// Checks each given option and applies it to s, in the table's order (no checks between options).
void apply(const Given& given, Settings& s);

// The options the run folder saves, one "flag value" per line.
Given saved_only(const Given& given);
std::string options_text(const Given& given);
// Reads options.txt (empty if there is none); refuses a line that is not a saved option.
Given read_options_file(const std::string& path);
// Writes a temporary file beside it, checks the write, renames it over the old one.
void write_options_file(const std::string& path, const Given& given);
// The saved options, then the command line's, which win.
Given merged(const Given& saved, const Given& command_line);
// given without the flags listed that the command line does not give itself.
Given without_saved(const Given& given, const Given& command_line, const std::vector<std::string>& flags);

// For an error that names metadata keys ("... written with model.ba = off ..."): which options
// set them (" (options: --ba, --ba-depth-gradient)"), or "".
std::string metadata_hint(const std::string& message);

// A row's help with its default: base's value, or as the presets set it ("(default 4)", or
// "(default: the preset's; cpu 0.0004, paper 0.0002)" where they differ).
std::string help_of(const Option& o, const Settings* base = nullptr);

}  // namespace vkdba::cli
