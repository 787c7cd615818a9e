#pragma once
// A miniature VLM world for unit tests, made in memory in a second: dataset B and C JSONL over
// synthetic demonstrations (4 subjects: 3 train, 1 test), C samples with two contexts from other
// subjects, random patch tokens in a features.h5, and a tiny LLaMA folder with a SentencePiece
// vocabulary trained on the samples' text.
#include <filesystem>
#include <string>

#include "ragruss/workflow/workflow.h"
#include "support/test_support.h"

namespace ragruss::vlm::testing {

struct MiniWorld {
  test::TempDir tmp;
  workflow::Workflow wf = workflow::Workflow::load_default();
  std::filesystem::path dataset, features, llm;
  int feature_dim = 12, patches = 3;
  std::int64_t frames = 0;
  // Writes everything; `llm_width` is the LLaMA's hidden size.
  explicit MiniWorld(int llm_width = 32);
  // A features file like `features` with another encoder id or width.
  std::filesystem::path other_features(const std::string& encoder_id, int dim) const;
};

}  // namespace ragruss::vlm::testing
