#pragma once
// Learning-rate schedule shared by every training step: linear warm-up, then cosine decay to
// min_lr (as Hugging Face's get_cosine_schedule_with_warmup with min_lr = 0).
#include <cstdint>

namespace ragruss::train {

struct CosineSchedule {
  double base_lr = 1e-4;         // peak learning rate, > 0
  double min_lr = 0.0;           // floor at the end, >= 0
  double warmup_fraction = 0.1;  // share of total steps spent warming up, [0, 1)
  std::int64_t total_steps = 1;  // >= 1

  // Learning rate for optimiser step `step` (0-based).
  double lr(std::int64_t step) const;
};

}  // namespace ragruss::train
