#include "vlm/fixture.h"

#include <torch/torch.h>

#include <fstream>

#include "dataset/synthetic.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/resources.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/features/features.h"
#include "ragruss/h5/h5.h"
#include "ragruss/llm/conversation.h"
#include "ragruss/llm/lora.h"
#include "ragruss/llm/tokenizer.h"

namespace fs = std::filesystem;

namespace ragruss::vlm::testing {

namespace {

void write_features(const fs::path& path, std::int64_t frames, int patches, int dim, const std::string& encoder_id) {
  torch::manual_seed(7);
  const at::Tensor patch = torch::randn({frames, patches, dim});
  const at::Tensor cls = torch::randn({frames, dim});
  auto f = h5::File::create(path);
  f.set_attribute("/", "format", features::kFeaturesFormat);
  f.set_attribute("/", "format_version", static_cast<std::int64_t>(features::kFeaturesFormatVersion));
  f.set_attribute("/", "encoder_id", encoder_id);
  f.set_attribute("/", "layer", static_cast<std::int64_t>(-2));
  const auto F = static_cast<std::uint64_t>(frames), P = static_cast<std::uint64_t>(patches),
             D = static_cast<std::uint64_t>(dim);
  f.create_dataset("cls", h5::DType::f32, {F, D}).write_rows(0, F, cls.data_ptr<float>());
  f.create_dataset("patches", h5::DType::f32, {F, P, D}).write_rows(0, F, patch.data_ptr<float>());
  f.close();
}

std::string jsonl(const std::vector<nlohmann::ordered_json>& v) {
  std::string s;
  for (const auto& x : v) s += x.dump() + "\n";
  return s;
}

}  // namespace

MiniWorld::MiniWorld(int llm_width) {
  dataset = tmp / "dataset";
  features = tmp / "features.h5";
  llm = tmp / "llm";
  fs::create_directories(dataset);
  std::vector<demo::SubjectFrames> demos;
  for (int s = 0; s < 4; ++s) demos.push_back(dataset::testing::synthetic_subject(wf, "vol_00" + std::to_string(s)));
  dataset::Recipe recipe = dataset::load_recipe(find_resource("datasets/carotid.yaml"));
  recipe.split.train_count = 3;
  recipe.split.test_count = 1;
  recipe.triplets.per_entry = 2;
  const auto index = dataset::build_index(demos, recipe, wf, 3);
  frames = static_cast<std::int64_t>(index.frames.size());
  write_file_atomic(dataset / "recipe.yaml", read_text_file(find_resource("datasets/carotid.yaml")));
  std::vector<nlohmann::ordered_json> b_train, b_test, c_train, c_test;
  for (std::int64_t f = 0; f < frames; ++f) {
    auto s = dataset::make_b_sample(index, f, recipe, 3);
    (s["split"] == "train" ? b_train : b_test).push_back(s);
  }
  for (std::size_t e = 0; e < index.train.size(); ++e)
    c_train.push_back(dataset::make_c_sample(index, dataset::Split::train, e, recipe, wf, 3));
  for (std::size_t e = 0; e < index.test.size(); ++e)
    c_test.push_back(dataset::make_c_sample(index, dataset::Split::test, e, recipe, wf, 3));
  // Two contexts per sample from training samples of other subjects (what ragruss icl writes).
  auto with_contexts = [&](std::vector<nlohmann::ordered_json>& samples, bool train) {
    for (std::size_t i = 0; i < samples.size(); ++i) {
      auto& s = samples[i];
      for (std::size_t j = 0, added = 0; added < 2 && j < c_train.size(); ++j) {
        const auto& c = c_train[(i * 7 + j * 3) % c_train.size()];
        if (c["subject"] == s["subject"]) continue;
        s["contexts"].push_back(dataset::make_context(c, 0.9 - 0.1 * static_cast<double>(added)));
        ++added;
      }
      s["k"] = train ? static_cast<int>(i % 3) : 2;
    }
  };
  auto c_train_plain = c_train;
  with_contexts(c_test, false);
  with_contexts(c_train, true);
  (void)c_train_plain;
  write_file_atomic(dataset / "b_train.jsonl", jsonl(b_train));
  write_file_atomic(dataset / "b_test.jsonl", jsonl(b_test));
  write_file_atomic(dataset / "c_train.jsonl", jsonl(c_train));
  write_file_atomic(dataset / "c_test.jsonl", jsonl(c_test));
  write_features(features, frames, patches, feature_dim, "encoder-a");

  // The tiny LLaMA and its vocabulary, trained on the prompts the steps build.
  const dataset::PromptOptions prompt;
  const std::string task = dataset::task_description(wf, prompt);
  std::vector<std::string> sentences;
  for (const auto& s : c_train) {
    auto p = dataset::build_prompt(s, static_cast<int>(s["contexts"].size()), task, prompt);
    std::vector<llm::Message> m;
    for (const auto& t : p.conversations) m.push_back({t["from"], t["value"]});
    sentences.push_back(llm::render_prompt(m));
  }
  for (const auto& s : b_train)
    sentences.push_back(s["conversations"][0]["value"].get<std::string>() + " " +
                        s["conversations"][1]["value"].get<std::string>());
  llm::TokenizerTrainOptions to;
  to.vocab_size = 400;
  const auto tok = llm::train_tokenizer(sentences, to);
  llm::LlamaConfig lc;
  lc.vocab_size = tok.vocab_size();
  lc.hidden_size = llm_width;
  lc.intermediate_size = 2 * llm_width;
  lc.num_hidden_layers = 2;
  lc.num_attention_heads = 2;
  lc.max_position_embeddings = 2048;
  auto model = llm::make_llama(lc, 11);
  llm::export_hf_folder(model, llm);
  tok.save(llm / "tokenizer.model");
}

fs::path MiniWorld::other_features(const std::string& encoder_id, int dim) const {
  const fs::path p = tmp / ("features_" + encoder_id + "_" + std::to_string(dim) + ".h5");
  write_features(p, frames, patches, dim, encoder_id);
  return p;
}

}  // namespace ragruss::vlm::testing
