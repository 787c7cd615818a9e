#include "ragruss/core/progress.h"

#include <unistd.h>

#include <cstdio>
#include <iostream>
#include <sstream>

namespace ragruss {

namespace {
std::atomic<bool> g_enabled{true};
std::string format_seconds(double s) {
  if (!(s >= 0) || s > 1e7) return "?";
  const long t = static_cast<long>(s + 0.5);
  char buf[32];
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%ldh%02ldm", t / 3600, (t / 60) % 60);
  else
    std::snprintf(buf, sizeof buf, "%ldm%02lds", t / 60, t % 60);
  return buf;
}
}  // namespace

void Progress::set_enabled(bool enabled) { g_enabled = enabled; }

Progress::Progress(std::string label, std::uint64_t total, std::string unit)
    : label_(std::move(label)), unit_(std::move(unit)), total_(total) {
  start_ = last_ = std::chrono::steady_clock::now();
  tty_ = ::isatty(STDERR_FILENO) != 0;
}

Progress::~Progress() { finish(); }

void Progress::tick(std::uint64_t n) {
  done_ += n;
  if (!g_enabled) return;
  const auto now = std::chrono::steady_clock::now();
  const double since = std::chrono::duration<double>(now - last_).count();
  if (since < (tty_ ? 0.2 : plain_interval_s_)) return;
  std::unique_lock<std::mutex> lock(mutex_, std::try_to_lock);
  if (!lock.owns_lock() || finished_) return;
  last_ = now;
  render(false);
}

void Progress::finish() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (finished_) return;
  finished_ = true;
  if (g_enabled) render(true);
}

void Progress::render(bool final_line) {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const std::uint64_t done = done_.load();
  const double rate = elapsed > 0 ? done / elapsed : 0.0;
  const double eta = rate > 0 && total_ > done ? (total_ - done) / rate : 0.0;
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(1);
  if (tty_) {
    const int width = 30;
    const int filled = total_ ? static_cast<int>(width * static_cast<double>(done) / total_) : 0;
    os << "\r" << label_ << " [" << std::string(std::min(filled, width), '#')
       << std::string(width - std::min(filled, width), '.') << "] " << done << "/" << total_ << " " << rate << " "
       << unit_ << "/s";
    os << (final_line ? " in " + format_seconds(elapsed) + "\n" : " ETA " + format_seconds(eta) + "   ");
  } else {
    os << label_ << ": " << done << "/" << total_ << " " << unit_ << " (" << rate << " " << unit_ << "/s, "
       << (final_line ? "done in " + format_seconds(elapsed) : "ETA " + format_seconds(eta)) << ")\n";
  }
  std::cerr << os.str() << std::flush;
}

}  // namespace ragruss
