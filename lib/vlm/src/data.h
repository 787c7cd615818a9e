#pragma once
// Internal to lib/vlm: training samples and the frames' patch tokens in memory.
#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <unordered_map>
#include <vector>

#include "ragruss/llm/conversation.h"

namespace ragruss::workflow {
class Workflow;
}
namespace ragruss::features {
class FeatureFile;
}

namespace ragruss::vlm {

struct VlmModel;

// Patch tokens of a set of frames, read once from features.h5.
class PatchCache {
 public:
  PatchCache(const features::FeatureFile& file, std::vector<std::int64_t> frame_ids);
  at::Tensor get(const std::vector<std::int64_t>& frame_ids) const;  // (n, P, D) float32
  std::int64_t frames() const { return static_cast<std::int64_t>(index_.size()); }

 private:
  at::Tensor rows_;  // (F', P, D) float32
  std::unordered_map<std::int64_t, std::int64_t> index_;
};

struct TokenizedSample {
  llm::TokenizedConversation conversation;
  std::vector<std::int64_t> frames;  // frame store ids, image slot order
};

// Mean next-token loss of samples (right-padded batch), visual tokens projected with autograd.
at::Tensor batch_loss(VlmModel& model, const std::vector<const TokenizedSample*>& samples, const PatchCache& patches,
                      std::int64_t& labelled, std::int64_t& tokens);
// Mean loss over `samples` without autograd, in micro-batches.
double mean_loss(VlmModel& model, const std::vector<TokenizedSample>& samples, const PatchCache& patches,
                 int micro_batch);

// The workflow a dataset folder was built with (its recipe), or `workflow_file` when given.
workflow::Workflow dataset_workflow(const std::filesystem::path& dataset_dir,
                                    const std::filesystem::path& workflow_file);

// Every frame id the samples use.
std::vector<std::int64_t> frames_of(const std::vector<TokenizedSample>& samples);

// sha256 over the given strings (fingerprints of options and data).
std::string fingerprint_of(const std::vector<std::string>& parts);

}  // namespace ragruss::vlm
