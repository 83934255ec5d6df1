#pragma once
// The option table on a CLI11 app: each row becomes an option with its help and default, and
// after parsing, given() lists the values the command line set, for the table's own checker.
#include <CLI/CLI.hpp>
#include <deque>
#include <string>
#include <vector>

#include "host/cli/options.h"

namespace vkdba::cli {

class TableOptions {
 public:
  // Adds the rows named in flags (all rows if empty) to app; base gives the defaults --help
  // shows (nullptr: the presets').
  explicit TableOptions(CLI::App& app, const std::vector<std::string>& flags = {}, const Settings* base = nullptr);
  // After app.parse: the options given, in the table's order (a repeated one: its last value).
  Given given() const;

 private:
  struct Row {
    const Option* option;
    CLI::Option* cli;
    std::string* text;
  };
  std::vector<Row> rows_;
  std::deque<std::string> texts_;  // stable addresses for CLI11 to write into
};

// CLI11's parse errors as vkdba reports them: "<tool>: <what> (--help lists the options)".
void report_parse_errors(CLI::App& app, const std::string& tool);

}  // namespace vkdba::cli
