#include "data.h"

#include <algorithm>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/resources.h"
#include "ragruss/dataset/recipe.h"
#include "ragruss/features/features.h"
#include "ragruss/vlm/vlm.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::vlm {

PatchCache::PatchCache(const features::FeatureFile& file, std::vector<std::int64_t> ids) {
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  for (std::size_t i = 0; i < ids.size(); ++i) index_[ids[i]] = static_cast<std::int64_t>(i);
  rows_ = ids.empty() ? torch::empty({0, file.patches(), file.dim()}) : file.patch_tokens(ids);
}

at::Tensor PatchCache::get(const std::vector<std::int64_t>& frame_ids) const {
  std::vector<std::int64_t> rows;
  rows.reserve(frame_ids.size());
  for (auto f : frame_ids) {
    const auto it = index_.find(f);
    RAGRUSS_CHECK(it != index_.end(), "frame " << f << " has no cached patch tokens");
    rows.push_back(it->second);
  }
  return rows_.index_select(0, torch::tensor(rows, torch::kLong));
}

at::Tensor batch_loss(VlmModel& model, const std::vector<const TokenizedSample*>& samples, const PatchCache& patches,
                      std::int64_t& labelled, std::int64_t& tokens) {
  std::vector<std::int64_t> all_frames;
  for (const auto* s : samples) all_frames.insert(all_frames.end(), s->frames.begin(), s->frames.end());
  // One projector call for every frame of the micro-batch.
  const at::Tensor visual = all_frames.empty() ? at::Tensor() : model.project(patches.get(all_frames));
  std::vector<llm::SplicedSequence> seqs;
  std::int64_t offset = 0;
  const auto embed = [&](const at::Tensor& ids) { return model.llm->embed(ids.to(model.llm->device())); };
  for (const auto* s : samples) {
    const auto n = static_cast<std::int64_t>(s->frames.size());
    seqs.push_back(
        llm::splice_image_embeddings(s->conversation, n ? visual.narrow(0, offset, n) : at::Tensor(), embed));
    offset += n;
  }
  const llm::PaddedBatch batch = llm::pad_batch(seqs, /*left_padding=*/false);
  const at::Tensor logits = model.llm->forward_embeds(batch.embeds, batch.attention_mask);
  labelled = (batch.labels.narrow(1, 1, batch.labels.size(1) - 1) != llm::kIgnoreIndex).sum().item<std::int64_t>();
  tokens = batch.attention_mask.sum().item<std::int64_t>();
  return llm::causal_lm_loss(logits, batch.labels);
}

double mean_loss(VlmModel& model, const std::vector<TokenizedSample>& samples, const PatchCache& patches, int micro) {
  torch::NoGradGuard no_grad;
  const bool was_training = model.llm->is_training();
  model.llm->eval();
  model.projector->eval();
  double sum = 0.0;
  std::int64_t count = 0;
  for (std::size_t i = 0; i < samples.size(); i += static_cast<std::size_t>(micro)) {
    std::vector<const TokenizedSample*> batch;
    for (std::size_t j = i; j < std::min(samples.size(), i + static_cast<std::size_t>(micro)); ++j)
      batch.push_back(&samples[j]);
    std::int64_t labelled = 0, tokens = 0;
    const double loss = batch_loss(model, batch, patches, labelled, tokens).item<double>();
    sum += loss * static_cast<double>(labelled);
    count += labelled;
  }
  if (was_training) {
    model.llm->train();
    model.projector->train();
  }
  return count ? sum / static_cast<double>(count) : 0.0;
}

workflow::Workflow dataset_workflow(const fs::path& dataset_dir, const fs::path& workflow_file) {
  if (!workflow_file.empty()) return workflow::Workflow::load(resolve_path(workflow_file.string()));
  return workflow::Workflow::load(resolve_path(dataset::load_dataset_recipe(dataset_dir).workflow));
}

std::vector<std::int64_t> frames_of(const std::vector<TokenizedSample>& samples) {
  std::vector<std::int64_t> out;
  for (const auto& s : samples) out.insert(out.end(), s.frames.begin(), s.frames.end());
  return out;
}

std::string fingerprint_of(const std::vector<std::string>& parts) {
  std::string all;
  for (const auto& p : parts) all += sha256_hex(p) + "\n";
  return sha256_hex(all);
}

}  // namespace ragruss::vlm
