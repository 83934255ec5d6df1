// vkdba-test: cpu-only
// The command line's option table: every bad value is refused naming the flag and the value, the
// saved options read back to the same settings, each metadata key a row names is one its value
// changes, and --help shows the presets' own defaults.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include "host/cli/ba_command.h"
#include "host/cli/command_line.h"
#include "host/cli/options.h"
#include "host/common/error.h"

using namespace vkdba;
using namespace vkdba::cli;
namespace fs = std::filesystem;

static std::string error_of(const Given& g) {
  try {
    settings_from(g);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(CliOptions, RefusesBadValuesNamingFlagAndValue) {
  const std::map<std::pair<std::string, std::string>, std::string> cases = {
      {{"--steps", "-5"}, "--steps takes an integer from 1 to 1099511627776, not '-5'"},
      {{"--epochs", "0"}, "--epochs takes an integer from 1 to 100000, not '0'"},
      {{"--batch", "2x"}, "--batch takes an integer, not '2x'"},
      {{"--batch", "99999999999"}, "--batch takes an integer from 1 to 1024, not '99999999999'"},
      {{"--batch", "99999999999999999999999"}, "--batch takes an integer from 1 to 1024, not '99999999999999999999999'"},
      {{"--batch", "0"}, "--batch takes an integer from 1 to 1024, not '0'"},
      {{"--batch", ""}, "--batch takes an integer, not ''"},
      {{"--batch", " 4"}, "--batch takes an integer, not ' 4'"},
      {{"--lr", "inf"}, "--lr takes a finite number, not 'inf'"},
      {{"--lr", "nan"}, "--lr takes a finite number, not 'nan'"},
      {{"--lr", "0"}, "--lr takes a number > 0, not '0'"},
      {{"--lr", "1e-3x"}, "--lr takes a finite number, not '1e-3x'"},
      {{"--ema", "1"}, "--ema takes a number >= 0 and < 1, not '1'"},
      {{"--minutes", "-2"}, "--minutes takes a number > 0 and <= 1e+07, not '-2'"},
      {{"--seed", "1.5"}, "--seed takes an integer, not '1.5'"},
      {{"--ba-iterations", "0"}, "--ba-iterations takes an integer from 1 to 100, not '0'"},
      {{"--smoothness-order", "3"}, "--smoothness-order takes an integer from 1 to 2, not '3'"},
      {{"--ba", "of"}, "--ba takes off, on or prior, not 'of'"},
      {{"--preset", "big"}, "--preset takes cpu, paper or tiny, not 'big'"},
      {{"--decoder-channels", "4,4,8,8"}, "--decoder-channels takes 5 positive widths"},
      {{"--decoder-channels", "4,4,8,8,0"}, "--decoder-channels takes 5 positive widths"},
      {{"--decoder-channels", "4,4,8,8,16,"}, "--decoder-channels takes 5 positive widths"},
      {{"--max-depth", "-1"}, "--max-depth takes a number > 0, not '-1'"},
  };
  for (auto& [given, want] : cases) {
    const std::string got = error_of({given});
    EXPECT_EQ(got.substr(0, want.size()), want) << given.first << " " << given.second;
  }
  EXPECT_EQ(error_of({{"--ba-depth-gradient", "off"}}).substr(0, 46), "--ba-depth-gradient off with --synthesis-depth");
  EXPECT_EQ(error_of({{"--eval-weights", "ema"}}), "--eval-weights ema needs a run trained with --ema");
  EXPECT_EQ(error_of({{"--nope", "1"}}), "unknown option '--nope'");
  // The same values are accepted where they lie inside the range.
  EXPECT_EQ(error_of({{"--steps", "5"}, {"--batch", "2"}, {"--lr", "1e-3"}, {"--ema", "0.99"}}), "");
}

TEST(CliOptions, PresetOwnsItsDefaults) {
  const Settings cpu = preset_settings("cpu"), paper = preset_settings("paper");
  EXPECT_EQ(cpu.train.lr, 4e-4f);
  EXPECT_EQ(paper.train.lr, 2e-4f);
  EXPECT_EQ(cpu.train.model.ba_options.iterations, 2);
  EXPECT_EQ(paper.train.model.ba_options.iterations, 6);
  // An option replaces the preset's value; without it, the preset's stands.
  EXPECT_EQ(settings_from({{"--preset", "paper"}}).train.lr, 2e-4f);
  EXPECT_EQ(settings_from({{"--preset", "paper"}, {"--lr", "1e-3"}}).train.lr, 1e-3f);
  EXPECT_EQ(settings_from({{"--ba-iterations", "3"}}).train.model.ba_options.iterations, 3);
  EXPECT_EQ(settings_from({{"--preset", "paper"}}).train.model.decoder.ch[0], 16);
  EXPECT_EQ(settings_from({}).run, "runs/cpu-ba-prior");
  EXPECT_EQ(settings_from({{"--preset", "tiny"}, {"--ba", "off"}}).run, "runs/tiny-ba-off");
}

// What each row's value is shown as is a value the row takes, and it gives the same settings.
TEST(CliOptions, ShownDefaultsAreValidValues) {
  const Settings base = preset_settings("cpu");
  for (const Option& o : options()) {
    const std::string v = o.show(base);
    if (v.empty()) continue;
    Settings s = settings_from({{o.flag, v}});
    EXPECT_EQ(o.show(s), v) << o.flag;
    EXPECT_EQ(s.train.model.to_metadata(), base.train.model.to_metadata()) << o.flag << " " << v;
  }
}

// A non-default value of each row that names a metadata key changes that key, and only rows
// that name it change it: the table's keys are the checkpoint's.
TEST(CliOptions, MetadataKeysAreTheOnesTheValuesChange) {
  const std::map<std::string, std::string> other = {
      {"--preset", "tiny"}, {"--ba", "on"}, {"--prior-weight", "3"}, {"--ba-depth-gradient", "off"},
      {"--ba-iterations", "5"}, {"--batch", "2"}, {"--max-depth", "80"}, {"--synthesis-depth", "both"},
      {"--smoothness-order", "2"}, {"--smoothness-weight", "0.01"}, {"--automask", "on"}, {"--loss-resolution", "scale"},
      {"--init-depth", "10"}, {"--depth-norm", "none"}, {"--translation-scale", "0.02"}, {"--seed", "3"},
      {"--disp-heads", "residual"}, {"--decoder-channels", "4,4,8,8,16"}, {"--decoder-bn", "on"}, {"--ema", "0.9"}, {"--input-norm", "imagenet"}};
  auto metadata = [](const Settings& s) {
    auto m = s.train.model.to_metadata();
    m["train.seed"] = std::to_string(s.train.seed);
    m["train.ema_decay"] = std::to_string(s.train.ema_decay);
    return m;
  };
  const auto base = metadata(settings_from({}));
  for (const Option& o : options()) {
    if (o.metadata.empty()) continue;
    ASSERT_TRUE(other.count(o.flag)) << o.flag << " has no test value";
    Given g = {{o.flag, other.at(o.flag)}};
    if (o.flag == "--ba-depth-gradient") g.push_back({"--synthesis-depth", "network"});
    const auto m = metadata(settings_from(g));
    ASSERT_TRUE(base.count(o.metadata)) << o.flag << ": no metadata key " << o.metadata;
    EXPECT_NE(m.at(o.metadata), base.at(o.metadata)) << o.flag << " does not change " << o.metadata;
    if (o.flag == "--preset" || o.flag == "--ba-depth-gradient") continue;  // a preset changes many; with its partner
    for (auto& [k, v] : m) {
      if (k == o.metadata) continue;
      EXPECT_EQ(v, base.at(k)) << o.flag << " also changes " << k << ", which its row does not name";
    }
  }
}

TEST(CliOptions, SavedOptionsRoundTrip) {
  const fs::path dir = fs::temp_directory_path() / "vkdba_test_cli";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string path = (dir / "options.txt").string();
  const Given given = {{"--run", "runs/x"},  {"--preset", "tiny"},       {"--ba", "off"},      {"--lr", "1e-3"},
                       {"--steps", "5"},     {"--decoder-channels", "4,4,8,8,16"}, {"--ema", "0.9"},
                       {"--no-progress", ""}, {"--seed", "7"}};
  write_options_file(path, given);
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  const Given read = read_options_file(path);
  EXPECT_EQ(read, saved_only(given));
  for (auto& [f, v] : read) EXPECT_TRUE(find_option(f)->saved) << f << " is not a run option but was saved";
  // The saved ones give the same model and schedule; eval's own options are not among them.
  const Settings a = settings_from(given), b = settings_from(read);
  EXPECT_EQ(a.train.model.to_metadata(), b.train.model.to_metadata());
  EXPECT_EQ(a.train.lr, b.train.lr);
  EXPECT_EQ(a.train.ema_decay, b.train.ema_decay);
  EXPECT_EQ(a.train.seed, b.train.seed);
  EXPECT_EQ(b.train.steps, 0);  // --steps is this training's, not the run's
  // The command line wins over the saved options; the result is in the table's order.
  const Given m = merged(read, {{"--lr", "2e-3"}, {"--batch", "2"}});
  EXPECT_EQ(settings_from(m).train.lr, 2e-3f);
  EXPECT_EQ(settings_from(m).train.model.batch, 2);
  EXPECT_EQ(m.front().first, "--preset");
  // A line that is no run option is refused, naming the file and the line.
  std::ofstream(path) << "--preset tiny\n--steps 5\n";
  try {
    read_options_file(path);
    FAIL() << "accepted --steps in options.txt";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(path + " line 2"), std::string::npos) << e.what();
  }
  // A value the table refuses is named with the file it came from.
  try {
    settings_from({{"--batch", "0"}}, path);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), path + ": --batch takes an integer from 1 to 1024, not '0'");
  }
  // A folder that is not there: the write fails naming the file, and nothing is left behind.
  EXPECT_THROW(write_options_file((dir / "missing" / "options.txt").string(), given), Error);
  fs::remove_all(dir);
}

TEST(CliOptions, HelpListsEveryOptionWithThePresetsDefaults) {
  CLI::App app{"test"};
  TableOptions table(app);
  const std::string help = app.help();
  for (const Option& o : options()) EXPECT_NE(help.find(o.flag), std::string::npos) << o.flag;
  EXPECT_NE(help.find("(default: the preset's; cpu 2, paper 6)"), std::string::npos) << help;
  EXPECT_NE(help.find("(default: the preset's; cpu 0.0004, paper 0.0002)"), std::string::npos) << help;
  EXPECT_NE(help.find("(default: the preset's; cpu 8,16,32,64,128, paper 16,32,64,128,256)"), std::string::npos);
  // Parsing collects what was given, the last of a repeated option.
  const char* argv[] = {"test", "--batch", "2", "--resume", "--batch", "3"};
  app.parse(6, const_cast<char**>(argv));
  EXPECT_EQ(table.given(), (Given{{"--batch", "3"}, {"--resume", ""}}));
}

TEST(CliOptions, MetadataHintNamesTheOptions) {
  EXPECT_EQ(metadata_hint("checkpoint c was written with model.ba = off, but this run has model.ba = on"),
            " (set by --ba, --ba-depth-gradient)");
  EXPECT_EQ(metadata_hint("model.ba.iterations = 2"), "");
  EXPECT_EQ(metadata_hint("with model.ba.iterations = 2"), " (set by --ba-iterations)");
}

TEST(CliBaCommand, RefusesBadOptions) {
  auto error = [](const std::string& key, const std::string& v) {
    BAOptions o;
    try {
      set_ba_option(o, key, v, "--" + key);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_EQ(error("eps", "nan"), "--eps takes a finite number, not 'nan'");
  EXPECT_EQ(error("eps", "0"), "--eps takes a number > 0, not '0'");
  EXPECT_EQ(error("truncate", "-5"), "--truncate takes an integer from 0 to 1000, not '-5'");
  EXPECT_EQ(error("iterations", "2.7"), "--iterations takes an integer, not '2.7'");
  EXPECT_EQ(error("tau", "inf"), "");  // infinity: the plain step
  EXPECT_EQ(error("tau", "-1"), "--tau takes a number >= 0, not '-1'");
  EXPECT_EQ(error("colour", "1"), "unknown option '--colour'");
  BAOptions o;
  o.iterations = 2;
  o.truncate = 3;
  EXPECT_THROW(check_ba_options(o), Error);
}

TEST(CliBaCommand, RefusesBadInputs) {
  TensorFile f;
  f.source = "in.safetensors";
  f.tensors["depth"] = {{1, 1, 1, 2}, {2.0f, 3.0f}};
  f.tensors["K"] = {{1, 3, 3}, {6, 0, 4, 0, 6, 4, 0, 0, 1}};
  EXPECT_NO_THROW(check_ba_inputs(f));
  auto message = [&](TensorFile g) {
    try {
      check_ba_inputs(g);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  TensorFile g = f;
  g.tensors["depth"].data[1] = NAN;
  EXPECT_EQ(message(g), "in.safetensors: tensor depth has nan at index 1");
  g = f;
  g.tensors["depth"].data[0] = 0;
  EXPECT_EQ(message(g), "in.safetensors: tensor depth has 0 at index 0: depths must be positive");
  g = f;
  g.tensors["K"].data[0] = 0;
  EXPECT_EQ(message(g), "in.safetensors: tensor K[0] has fx = 0, fy = 6: focal lengths must be positive");
}
