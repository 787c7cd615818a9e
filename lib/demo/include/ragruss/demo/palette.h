#pragma once
// The stage colours of every figure (demos' trajectory plots, evaluate's closed-loop figures): one
// palette, so a stage has the same colour in both. Matplotlib's tab10, stage 1 first.
#include <array>

namespace ragruss::demo {

// {r, g, b} of `stage` (1-based; stages past 10 wrap); stage <= 0 (none, invalid) is dark grey.
inline std::array<int, 3> stage_rgb(int stage) {
  static constexpr int kTab10[10][3] = {{31, 119, 180},  {255, 127, 14}, {44, 160, 44},   {214, 39, 40},
                                        {148, 103, 189}, {140, 86, 75},  {227, 119, 194}, {127, 127, 127},
                                        {188, 189, 34},  {23, 190, 207}};
  if (stage <= 0) return {60, 60, 60};
  const int* c = kTab10[(stage - 1) % 10];
  return {c[0], c[1], c[2]};
}

}  // namespace ragruss::demo
