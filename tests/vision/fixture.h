#pragma once
// The Hugging Face tiny CLIP fixture (../shared/fixtures/hf_tiny/clip_vision): weights in both
// formats, its preprocessor config and transformers' outputs in expected.safetensors
// (image_u8 (224, 224) uint8, pixel_values (1, 3, 224, 224), hidden_states_minus2 and
// last_hidden_state (1, 50, 64), pooled_post_layernorm (1, 64)).
#include <ATen/ATen.h>

#include <filesystem>
#include <string>

#include "ragruss/checkpoint/checkpoint.h"
#include "support/test_support.h"

namespace ragruss::test {

inline constexpr const char* kClipFixture = "fixtures/hf_tiny/clip_vision";

inline at::Tensor expected_tensor(const std::filesystem::path& fixture, const std::string& name) {
  const auto file = checkpoint::read_safetensors(fixture / "expected.safetensors");
  auto it = file.tensors.find(name);
  if (it == file.tensors.end()) throw std::runtime_error("expected.safetensors has no " + name);
  return it->second.clone();
}

inline double max_abs_diff(const at::Tensor& a, const at::Tensor& b) {
  return (a.to(at::kDouble) - b.to(at::kDouble)).abs().max().item<double>();
}

// A copy of the fixture folder with only the named weight file (so the loader must use it).
inline void copy_fixture(const std::filesystem::path& fixture, const std::filesystem::path& dest,
                         const std::string& weights) {
  std::filesystem::create_directories(dest);
  for (const char* f : {"config.json", "preprocessor_config.json"}) std::filesystem::copy_file(fixture / f, dest / f);
  std::filesystem::copy_file(fixture / weights, dest / weights);
}

}  // namespace ragruss::test
