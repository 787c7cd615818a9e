#pragma once
// Progress for long loops: a live bar with rate and ETA when stderr is a terminal, a plain line every
// `plain_interval_s` seconds (and at the end) otherwise. tick() is thread-safe and cheap.
#include <atomic>
#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>

namespace ragruss {

class Progress {
 public:
  Progress(std::string label, std::uint64_t total, std::string unit = "items");
  ~Progress();
  void tick(std::uint64_t n = 1);
  // Prints the final line (idempotent; also called by the destructor).
  void finish();
  std::uint64_t done() const { return done_.load(); }

  // Silences all progress output (tests, --quiet).
  static void set_enabled(bool enabled);

 private:
  void render(bool final_line);
  std::string label_, unit_;
  std::uint64_t total_;
  std::atomic<std::uint64_t> done_{0};
  std::chrono::steady_clock::time_point start_, last_;
  std::mutex mutex_;
  bool tty_ = false, finished_ = false;
  double plain_interval_s_ = 10.0;
};

}  // namespace ragruss
