#include "host/cli/command_line.h"

#include "host/common/error.h"

namespace vkdba::cli {

TableOptions::TableOptions(CLI::App& app, const std::vector<std::string>& flags, const Settings* base) {
  std::vector<const Option*> chosen;
  if (flags.empty()) {
    for (const Option& o : options()) chosen.push_back(&o);
  } else {
    for (auto& f : flags) {
      const Option* o = find_option(f);
      if (!o) fail("no option ", f, " in the table");
      chosen.push_back(o);
    }
  }
  for (const Option* o : chosen) {
    std::string* t = &texts_.emplace_back();
    std::string help = help_of(*o, base);
    CLI::Option* c = o->check.kind == Kind::Flag ? app.add_flag(o->flag)->description(help) : app.add_option(o->flag, *t, help);
    if (o->check.kind != Kind::Flag) c->type_name(o->arg)->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
    rows_.push_back({o, c, t});
  }
}

Given TableOptions::given() const {
  Given g;
  for (const Row& r : rows_)
    if (r.cli->count() > 0) g.push_back({r.option->flag, *r.text});
  return g;
}

void report_parse_errors(CLI::App& app, const std::string& tool) {
  app.failure_message([tool](const CLI::App*, const CLI::Error& e) {
    return tool + ": " + e.what() + " (--help lists the options)\n";
  });
}

}  // namespace vkdba::cli
