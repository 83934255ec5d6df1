#include "host/common/progress.h"

#include <unistd.h>

#include <cstdio>

namespace vkdba {

Progress::Progress(std::string label, int64_t total, int64_t start, std::string unit)
    : label_(std::move(label)), unit_(std::move(unit)), total_(total < 1 ? 1 : total), start_done_(start), done_(start),
      tty_(isatty(fileno(stderr)) != 0), start_(std::chrono::steady_clock::now()),
      last_draw_(start_ - std::chrono::seconds(1)) {}

Progress::~Progress() {
  if (!finished_) finish();
}

void Progress::update(int64_t done, const std::string& extra) {
  done_ = done;
  extra_ = extra;
  auto now = std::chrono::steady_clock::now();
  if (!updated_) {
    // The pace counts from the first item on: the first one also pays for warm-up (pipeline
    // builds), which would put a long run's first ETA hours off.
    updated_ = true;
    first_done_ = done;
    first_ = now;
  }
  const int step = static_cast<int>(20 * done_ / total_);
  if (tty_ ? now - last_draw_ > std::chrono::milliseconds(100) : step != last_step_) {
    last_draw_ = now;
    last_step_ = step;
    draw(false);
  }
}

void Progress::set_total(int64_t total) { total_ = total < 1 ? 1 : total; }

void Progress::finish(const std::string& extra) {
  if (finished_) return;
  if (!extra.empty()) extra_ = extra;
  finished_ = true;
  draw(true);
}

static std::string clock_text(double s) {
  if (s < 0 || s > 1e7) return "?";
  auto t = static_cast<long>(s + 0.5);
  char buf[32];
  if (t >= 3600) std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, t / 60 % 60, t % 60);
  else std::snprintf(buf, sizeof buf, "%ld:%02ld", t / 60, t % 60);
  return buf;
}

void Progress::draw(bool final_line) {
  double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double since_first = std::chrono::duration<double>(std::chrono::steady_clock::now() - first_).count();
  double rate = el > 0 ? (done_ - start_done_) / el : 0;
  if (updated_ && done_ > first_done_ && since_first > 0) rate = (done_ - first_done_) / since_first;
  const double eta = updated_ && done_ > first_done_ && rate > 0 ? (total_ - done_) / rate : -1;
  const int width = 24;
  int fill = static_cast<int>(width * done_ / total_);
  if (fill > width) fill = width;
  std::string bar(fill, '#');
  bar.append(width - fill, '.');
  std::fprintf(stderr, "%s%s [%s] %lld/%lld %.2f %s/s %s %s %s%s", tty_ ? "\r" : "", label_.c_str(),
               bar.c_str(), static_cast<long long>(done_), static_cast<long long>(total_), rate, unit_.c_str(),
               final_line ? "took" : "ETA", clock_text(final_line ? el : eta).c_str(),
               extra_.c_str(), tty_ ? "\033[K" : "");
  if (final_line || !tty_) std::fputc('\n', stderr);
  std::fflush(stderr);
}

}  // namespace vkdba
