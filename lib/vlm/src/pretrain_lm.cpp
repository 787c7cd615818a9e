// `ragruss pretrain-lm`: the embedded default's language model. No 7B weights exist here, so a
// SentencePiece vocabulary is trained on the toolkit's own text and a small LLaMA learns it by
// causal-LM pretraining; the result is a Hugging Face LLaMA folder like any other.
#include <torch/torch.h>

#include <algorithm>
#include <set>

#include "data.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/resources.h"
#include "ragruss/core/rng.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/llm/lora.h"
#include "ragruss/train/distributed.h"
#include "ragruss/vlm/steps.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::vlm {

namespace {

std::string without_images(std::string text, const std::string& placeholder) {
  for (const std::string& p : {placeholder + "\n", placeholder})
    for (std::size_t pos = text.find(p); pos != std::string::npos; pos = text.find(p)) text.erase(pos, p.size());
  return text;
}

nlohmann::ordered_json strip_images(nlohmann::ordered_json conversations, const std::string& placeholder) {
  for (auto& t : conversations) t["value"] = without_images(t["value"].get<std::string>(), placeholder);
  return conversations;
}

}  // namespace

PretrainLmSummary run_pretrain_lm(const PretrainLmRequest& r, train::ProcessGroup& group) {
  const PretrainLmOptions& o = r.options;
  const bool writer = group.env().is_main();
  std::unique_ptr<RunManifest> manifest;
  if (writer) {
    manifest = std::make_unique<RunManifest>("pretrain-lm", r.out_dir, o.train.seed);
    manifest->write_config(config::to_yaml(o));
  }
  o.prompt.validate();
  const auto wf = dataset_workflow(r.dataset_dir, {});
  const std::string task = dataset::task_description(wf, o.prompt);
  const fs::path b_file = r.dataset_dir / "b_train.jsonl", c_file = r.dataset_dir / "c_train.jsonl";
  const auto b = dataset::read_conversations(b_file);
  const auto c = dataset::read_conversations(c_file);
  RAGRUSS_CHECK(!b.empty() && !c.empty(), r.dataset_dir.string() << ": datasets B and C must hold training samples");

  // The texts: dataset B's and C's conversations as the later steps prompt them, images removed;
  // C samples get 0-2 retrieved-context blocks borrowed from other samples, so the layout of
  // finetune's prompts is known text too.
  std::vector<nlohmann::ordered_json> texts;
  const std::int64_t half = std::max<std::int64_t>(1, o.max_sequences / 2);
  for (auto i : even_subset(static_cast<std::int64_t>(b.size()), half))
    texts.push_back(strip_images(b[static_cast<std::size_t>(i)]["conversations"], o.prompt.image_placeholder));
  const auto cn = static_cast<std::int64_t>(c.size());
  for (auto i : even_subset(cn, o.max_sequences - std::min<std::int64_t>(half, static_cast<std::int64_t>(b.size())))) {
    nlohmann::ordered_json s = c[static_cast<std::size_t>(i)];
    Rng rng(o.train.seed, {0x6c6dULL, static_cast<std::uint64_t>(i)});
    const int k = static_cast<int>(rng.uniform_int(3));
    s["contexts"] = nlohmann::ordered_json::array();
    for (int j = 0; j < k; ++j)
      s["contexts"].push_back(dataset::make_context(c[rng.uniform_int(static_cast<std::uint64_t>(cn))], 0.0));
    texts.push_back(
        strip_images(dataset::build_prompt(s, k, task, o.prompt).conversations, o.prompt.image_placeholder));
  }
  // SentencePiece sentences: every distinct rendered text plus the workflow's own strings.
  std::set<std::string> unique;
  for (const auto& t : texts) unique.insert(llm::render_prompt(to_messages(t), o.conversation));
  for (int s = 1; s <= wf.stage_count(); ++s) {
    unique.insert(wf.stage(s).name);
    unique.insert(wf.stage(s).explanation);
  }
  for (const auto& a : wf.apis()) unique.insert(a.name);
  const std::vector<std::string> sentences(unique.begin(), unique.end());
  RAGRUSS_LOG(info, "pretrain-lm: training a " << o.tokenizer.vocab_size << "-piece vocabulary on " << sentences.size()
                                               << " distinct texts");
  const llm::Tokenizer tokenizer = llm::train_tokenizer(sentences, o.tokenizer);

  VlmModel m;
  m.tokenizer = std::make_shared<llm::Tokenizer>(llm::Tokenizer::from_serialized(tokenizer.serialized(), "trained"));
  m.spec.conversation = o.conversation;
  std::vector<std::string> answers;
  for (int s = 1; s <= wf.stage_count(); ++s) {
    answers.push_back(wf.stage(s).name);
    answers.push_back(wf.stage(s).explanation);
  }
  for (const auto& a : wf.apis()) answers.push_back(a.name);
  check_tokenizer_covers(*m.tokenizer, answers, "the trained tokenizer");

  llm::LlamaConfig lc;
  config::read(config::load_file(resolve_path(o.model)), lc);
  lc.vocab_size = m.tokenizer->vocab_size();  // derived: the vocabulary just trained
  lc.bos_token_id = m.tokenizer->bos_id();
  lc.eos_token_id = m.tokenizer->eos_id();
  lc.pad_token_id = std::max<std::int64_t>(0, m.tokenizer->pad_id());
  lc.validate();
  m.llm = llm::make_llama(lc, o.train.seed);

  // Causal-LM sequences over every token (questions and answers), cut at max_tokens.
  std::vector<std::vector<std::int64_t>> seqs;
  for (const auto& t : texts) {
    auto ids = m.tokenize(t).input_ids;
    if (static_cast<std::int64_t>(ids.size()) > o.max_tokens) ids.resize(static_cast<std::size_t>(o.max_tokens));
    seqs.push_back(std::move(ids));
  }
  std::vector<std::size_t> train_rows, val_rows;
  const std::size_t val_every =
      o.train.validation_samples > 0
          ? std::max<std::size_t>(2, seqs.size() / static_cast<std::size_t>(o.train.validation_samples))
          : 0;
  for (std::size_t i = 0; i < seqs.size(); ++i)
    (val_every && i % val_every == val_every - 1 ? val_rows : train_rows).push_back(i);
  auto batch_of = [&](const std::vector<std::size_t>& rows, std::int64_t& labelled, std::int64_t& tokens) {
    std::size_t longest = 0;
    for (auto i : rows) longest = std::max(longest, seqs[i].size());
    const auto b2 = static_cast<std::int64_t>(rows.size()), t = static_cast<std::int64_t>(longest);
    at::Tensor ids = torch::full({b2, t}, lc.pad_token_id, torch::kLong);
    at::Tensor mask = torch::zeros({b2, t}, torch::kLong);
    at::Tensor labels = torch::full({b2, t}, llm::kIgnoreIndex, torch::kLong);
    for (std::int64_t j = 0; j < b2; ++j) {
      const auto& s = seqs[rows[static_cast<std::size_t>(j)]];
      const auto n = static_cast<std::int64_t>(s.size());
      const at::Tensor row = torch::tensor(s, torch::kLong);
      ids[j].narrow(0, 0, n).copy_(row);
      labels[j].narrow(0, 0, n).copy_(row);
      mask[j].narrow(0, 0, n).fill_(1);
    }
    labelled = (labels.narrow(1, 1, t - 1) != llm::kIgnoreIndex).sum().item<std::int64_t>();
    tokens = mask.sum().item<std::int64_t>();
    return llm::causal_lm_loss(m.llm->forward(ids, mask), labels);
  };

  TrainingProblem p;
  p.name = "pretrain-lm";
  for (auto& prm : m.llm->named_parameters()) {
    p.parameter_names.push_back(prm.key());
    p.parameters.push_back(prm.value());
  }
  p.train_samples = static_cast<std::int64_t>(train_rows.size());
  p.loss = [&](const std::vector<std::int64_t>& idx, std::int64_t& labelled, std::int64_t& tokens) {
    std::vector<std::size_t> rows;
    for (auto i : idx) rows.push_back(train_rows[static_cast<std::size_t>(i)]);
    return batch_of(rows, labelled, tokens);
  };
  if (!val_rows.empty())
    p.validation_loss = [&] {
      torch::NoGradGuard no_grad;
      m.llm->eval();
      double sum = 0.0;
      std::int64_t count = 0;
      for (std::size_t i = 0; i < val_rows.size(); i += 8) {
        std::vector<std::size_t> rows(val_rows.begin() + static_cast<std::ptrdiff_t>(i),
                                      val_rows.begin() + static_cast<std::ptrdiff_t>(std::min(val_rows.size(), i + 8)));
        std::int64_t labelled = 0, tokens = 0;
        sum += batch_of(rows, labelled, tokens).item<double>() * static_cast<double>(labelled);
        count += labelled;
      }
      m.llm->train();
      return count ? sum / static_cast<double>(count) : 0.0;
    };
  p.fingerprint = fingerprint_of(
      {YAML::Dump(config::to_yaml(o)), sha256_file(b_file), sha256_file(c_file), tokenizer.serialized()});
  m.llm->train();
  PretrainLmSummary summary;
  summary.vocab_size = lc.vocab_size;
  summary.sequences = static_cast<std::int64_t>(seqs.size());
  for (const auto& t : p.parameters) summary.parameters += t.numel();
  RAGRUSS_LOG(info, "pretrain-lm: " << summary.parameters << " parameters, " << train_rows.size() << " training and "
                                    << val_rows.size() << " validation texts");
  summary.train = run_training(o.train, p, r.out_dir, group, r.stop_after_steps);
  if (writer && summary.train.complete) {
    m.llm->eval();
    llm::export_hf_folder(m.llm, r.out_dir);
    m.tokenizer->save(r.out_dir / kTokenizerFile);
    manifest->add_input(b_file);
    manifest->add_input(c_file);
    for (const char* f : {"config.json", "model.safetensors", kTokenizerFile, "metrics.jsonl"})
      manifest->add_output(r.out_dir / f);
    manifest->info() = summary.train.to_json();
    manifest->info()["vocab_size"] = summary.vocab_size;
    manifest->info()["parameters"] = summary.parameters;
    manifest->info()["sequences"] = summary.sequences;
    manifest->finish();
  }
  return summary;
}

}  // namespace ragruss::vlm
