#include "ragruss/train/schedule.h"

#include <algorithm>
#include <cmath>

namespace ragruss::train {

double CosineSchedule::lr(std::int64_t step) const {
  const std::int64_t warmup = static_cast<std::int64_t>(std::ceil(warmup_fraction * total_steps));
  if (step < warmup) return base_lr * static_cast<double>(step + 1) / static_cast<double>(warmup);
  const double progress =
      std::clamp(static_cast<double>(step - warmup) / std::max<std::int64_t>(1, total_steps - warmup), 0.0, 1.0);
  return min_lr + (base_lr - min_lr) * 0.5 * (1.0 + std::cos(M_PI * progress));
}

}  // namespace ragruss::train
