#pragma once
// Training checkpoints that resume exactly: parameters, optimiser state, the step counter and
// step-specific facts. With randomness derived from (seed, step) and the learning rate recomputed
// from the step, a resumed run reaches the same weights as an uninterrupted one at a fixed thread count.
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

namespace torch::nn {
class Module;
}
namespace torch::optim {
class Optimizer;
}

namespace ragruss::train {

inline constexpr const char* kStateFormat = "ragruss.train_state";
inline constexpr int kStateFormatVersion = 1;

struct TrainProgress {
  std::int64_t step = 0;   // optimiser steps completed
  std::int64_t epoch = 0;  // epochs completed
  nlohmann::json extra = nlohmann::json::object();
};

// Writes <dir>/{model.pt, optimizer.pt, state.json}; state.json last, so a half-written checkpoint
// is never taken for a complete one.
void save_state(const std::filesystem::path& dir, torch::nn::Module& model, torch::optim::Optimizer& optimizer,
                const TrainProgress& progress);
// Restores a checkpoint written by save_state; nullopt when `dir` holds none. A format mismatch or
// a checkpoint for a different model is a clear error.
std::optional<TrainProgress> load_state(const std::filesystem::path& dir, torch::nn::Module& model,
                                        torch::optim::Optimizer& optimizer);

// Appends one JSON object per line to a metrics file (created on first write), flushed each time.
class MetricsLog {
 public:
  explicit MetricsLog(std::filesystem::path path, bool enabled = true);
  void write(const nlohmann::json& record);
  // Drops records with step > `step` (a resumed run rewrites what it redoes; -1: every record, for a
  // fresh start) and any line that is not a JSON record (one a killed run left half-written).
  void truncate_after(std::int64_t step);
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  bool enabled_;
};

}  // namespace ragruss::train
