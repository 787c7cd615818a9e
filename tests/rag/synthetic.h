#pragma once
// Retriever entries for the rag tests: inputs that cluster by stage, with a per-subject offset the
// retriever must learn to ignore, and 4 triplets per anchor.
#include <torch/torch.h>

#include <cstdint>
#include <vector>

#include "ragruss/core/rng.h"
#include "ragruss/rag/train_retriever.h"

namespace ragruss::rag::fixtures {

inline constexpr int kStages = 8, kDim = 12;

// Entries whose inputs cluster by stage, with a per-subject offset the retriever must learn to ignore.
inline RetrieverData synthetic(int subjects, int per_stage, std::uint64_t seed, int subject_base = 0) {
  Rng rng(seed);
  std::vector<float> x;
  std::vector<std::int64_t> stage, subject;
  std::vector<std::vector<float>> center(kStages, std::vector<float>(kDim));
  Rng crng(99);
  for (auto& c : center)
    for (auto& v : c) v = static_cast<float>(crng.normal());
  for (int s = 0; s < subjects; ++s) {
    std::vector<float> offset(kDim);
    for (auto& v : offset) v = static_cast<float>(0.4 * rng.normal());
    for (int st = 0; st < kStages; ++st)
      for (int i = 0; i < per_stage; ++i) {
        for (int d = 0; d < kDim; ++d) x.push_back(center[st][d] + offset[d] + static_cast<float>(0.3 * rng.normal()));
        stage.push_back(st + 1);
        subject.push_back(subject_base + s);
      }
  }
  RetrieverData data;
  const auto n = static_cast<std::int64_t>(stage.size());
  data.inputs = torch::from_blob(x.data(), {n, kDim}, torch::kFloat).clone();
  data.stages = torch::tensor(stage, torch::kLong);
  data.subjects = torch::tensor(subject, torch::kLong);
  // 4 triplets per anchor: positive same stage other subject, negative other stage.
  const int K = 4;
  std::vector<std::int64_t> trip;
  for (std::int64_t a = 0; a < n; ++a)
    for (int k = 0; k < K; ++k) {
      std::int64_t p, ng;
      do p = static_cast<std::int64_t>(rng.uniform_int(n));
      while (stage[p] != stage[a] || subject[p] == subject[a]);
      do ng = static_cast<std::int64_t>(rng.uniform_int(n));
      while (stage[ng] == stage[a]);
      trip.push_back(p);
      trip.push_back(ng);
    }
  data.triplets = torch::tensor(trip, torch::kLong).view({n, K, 2});
  return data;
}

}  // namespace ragruss::rag::fixtures
