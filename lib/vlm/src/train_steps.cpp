// `ragruss pretrain-projector` and `ragruss finetune`.
#include <torch/torch.h>

#include <map>

#include "data.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/rng.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/features/features.h"
#include "ragruss/llm/lora.h"
#include "ragruss/train/distributed.h"
#include "ragruss/vlm/steps.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::vlm {

namespace {

features::FeatureFile open_features(const fs::path& file, const VlmModel& m) {
  auto f = features::FeatureFile::open(file);
  if (!m.spec.encoder_id.empty())
    RAGRUSS_CHECK(f.encoder_id() == m.spec.encoder_id,
                  file.string() << ": features come from another encoder (" << f.encoder_id().substr(0, 12)
                                << ") than the projector was trained on (" << m.spec.encoder_id.substr(0, 12) << ")");
  if (m.spec.projector.input_dim > 0)
    RAGRUSS_CHECK(f.dim() == m.spec.projector.input_dim,
                  file.string() << ": features of width " << f.dim() << ", the projector takes "
                                << m.spec.projector.input_dim << " (projector.input_dim)");
  return f;
}

// Frames must exist in the features file: a context naming a missing frame is bad input.
void check_frames(const std::vector<TokenizedSample>& samples, const features::FeatureFile& f,
                  const fs::path& data_file) {
  for (const auto& s : samples)
    for (auto id : s.frames)
      RAGRUSS_CHECK(id >= 0 && id < f.frames(), data_file.string()
                                                    << ": frame " << id << " is not in " << f.path().string() << " ("
                                                    << f.frames() << " frames)");
}

// Every sample fits the LLM's positions (text ids plus the visual tokens of its frames).
void check_lengths(const std::vector<TokenizedSample>& samples, const features::FeatureFile& f, const VlmModel& m,
                   const fs::path& data_file) {
  const std::int64_t limit = m.llm->config().max_position_embeddings;
  for (const auto& s : samples) {
    const std::int64_t visual = m.spec.projector.pool > 0 ? m.spec.projector.pool * m.spec.projector.pool : f.patches();
    const auto n = static_cast<std::int64_t>(s.conversation.input_ids.size()) +
                   static_cast<std::int64_t>(s.frames.size()) * (visual - 1);
    RAGRUSS_CHECK(n <= limit, data_file.string() << ": a sample of " << n << " positions exceeds the LLM's "
                                                 << "max_position_embeddings " << limit);
  }
}

TokenizedSample tokenize_b(const VlmModel& m, const nlohmann::ordered_json& s) {
  TokenizedSample t;
  t.conversation = m.tokenize(s.at("conversations"));
  t.frames = {s.at("frame").get<std::int64_t>()};
  return t;
}

TokenizedSample tokenize_c(const VlmModel& m, const nlohmann::ordered_json& s, int k, const std::string& task) {
  const auto p = dataset::build_prompt(s, k, task, m.spec.prompt);
  TokenizedSample t;
  t.conversation = m.tokenize(p.conversations);
  t.frames = p.frames;
  RAGRUSS_CHECK(t.frames.size() == t.conversation.image_positions.size(),
                s.value("id", std::string()) << ": " << t.frames.size() << " frames for "
                                             << t.conversation.image_positions.size() << " image placeholders");
  return t;
}

std::vector<std::string> workflow_strings(const workflow::Workflow& wf) {
  std::vector<std::string> out;
  for (int s = 1; s <= wf.stage_count(); ++s) {
    out.push_back(wf.stage(s).name);
    out.push_back(wf.stage(s).explanation);
  }
  for (const auto& a : wf.apis()) out.push_back(a.name);
  return out;
}

std::vector<TokenizedSample> select(const std::vector<TokenizedSample>& all, std::int64_t max) {
  std::vector<TokenizedSample> out;
  for (auto i : even_subset(static_cast<std::int64_t>(all.size()), max))
    out.push_back(all[static_cast<std::size_t>(i)]);
  return out;
}

// The trainable parameters of the model, named, in a fixed order.
void collect_trainable(VlmModel& m, TrainingProblem& p) {
  for (auto& prm : m.projector->named_parameters()) {
    p.parameter_names.push_back("projector." + prm.key());
    p.parameters.push_back(prm.value());
  }
  for (auto& prm : m.llm->named_parameters())
    if (prm.value().requires_grad()) {
      p.parameter_names.push_back("llm." + prm.key());
      p.parameters.push_back(prm.value());
    }
}

std::int64_t count(const std::vector<at::Tensor>& ps) {
  std::int64_t n = 0;
  for (const auto& t : ps) n += t.numel();
  return n;
}

void resolve_projector(ProjectorOptions& o, const features::FeatureFile& f, const VlmModel& m,
                       const std::string& where) {
  if (o.input_dim == 0) o.input_dim = f.dim();
  if (o.output_dim == 0) o.output_dim = static_cast<int>(m.llm->config().hidden_size);
  RAGRUSS_CHECK(o.input_dim == f.dim(), where << ": projector.input_dim " << o.input_dim
                                              << " differs from the features' width " << f.dim() << " ("
                                              << f.path().string() << ")");
  RAGRUSS_CHECK(o.output_dim == m.llm->config().hidden_size, where << ": projector.output_dim " << o.output_dim
                                                                   << " differs from the LLM width "
                                                                   << m.llm->config().hidden_size);
}

// A step's checked samples and their frames' patch tokens.
struct StepData {
  std::vector<TokenizedSample> train, val;
  std::unique_ptr<PatchCache> patches;
};

void load_patches(StepData& d, const features::FeatureFile& f, const VlmModel& m, const fs::path& train_file,
                  const fs::path& test_file) {
  check_frames(d.train, f, train_file);
  check_frames(d.val, f, test_file);
  check_lengths(d.train, f, m, train_file);
  check_lengths(d.val, f, m, test_file);
  auto frames = frames_of(d.train);
  for (auto id : frames_of(d.val)) frames.push_back(id);
  d.patches = std::make_unique<PatchCache>(f, frames);
}

// The model's trainable tensors trained on d's samples (d and m outlive the problem).
TrainingProblem make_problem(const std::string& name, VlmModel& m, const StepData& d, int micro_batch) {
  TrainingProblem p;
  p.name = name;
  collect_trainable(m, p);
  p.train_samples = static_cast<std::int64_t>(d.train.size());
  p.loss = [&m, &d](const std::vector<std::int64_t>& idx, std::int64_t& labelled, std::int64_t& tokens) {
    std::vector<const TokenizedSample*> batch;
    for (auto i : idx) batch.push_back(&d.train[static_cast<std::size_t>(i)]);
    return batch_loss(m, batch, *d.patches, labelled, tokens);
  };
  if (!d.val.empty())
    p.validation_loss = [&m, &d, micro_batch] { return mean_loss(m, d.val, *d.patches, micro_batch); };
  return p;
}

}  // namespace

std::vector<std::int64_t> finetune_rows(const std::vector<nlohmann::ordered_json>& json, const workflow::Workflow& wf,
                                        const FinetuneOptions& o, const fs::path& file) {
  RAGRUSS_CHECK(o.sampling == "stratified" || o.min_per_stage == 0,
                "finetune: min_per_stage " << o.min_per_stage << " needs sampling: stratified");
  std::vector<std::int64_t> kept, pool;
  for (std::size_t i = 0; i < json.size(); ++i) {
    const auto prev = json[i].find("previous_stage");
    const bool first = prev != json[i].end() && prev->is_string() && wf.find_stage(prev->get<std::string>()) == 0;
    (o.keep_first_queries && first ? kept : pool).push_back(static_cast<std::int64_t>(i));
  }
  const auto max = o.train.max_samples;
  if (o.keep_first_queries) {
    RAGRUSS_CHECK(!kept.empty(), file.string() << ": finetune: keep_first_queries: no sample without a previous stage"
                                               << " (the dataset's start_windows: true makes them)");
    RAGRUSS_CHECK(max <= 0 || static_cast<std::int64_t>(kept.size()) < max,
                  file.string() << ": finetune: keep_first_queries: the " << kept.size()
                                << " samples without a previous stage fill train.max_samples " << max);
  }
  const std::int64_t budget = max > 0 ? max - static_cast<std::int64_t>(kept.size()) : 0;
  // The stage of a sample's first answer (0: none of the workflow's).
  const auto answer_stage = [&](const nlohmann::ordered_json& s) {
    const auto c = s.find("conversations");
    if (c == s.end() || !c->is_array() || c->size() < 2) return 0;
    const auto& answer = (*c)[1];
    return answer.is_object() && answer.contains("value") && answer["value"].is_string()
               ? wf.find_stage(answer["value"].get<std::string>())
               : 0;
  };
  std::vector<int> stages;  // of every sample
  for (const auto& s : json) stages.push_back(answer_stage(s));
  std::vector<std::int64_t> chosen;
  if (o.sampling == "stratified") {
    std::vector<int> pool_stages;
    for (auto i : pool) {
      pool_stages.push_back(stages[static_cast<std::size_t>(i)]);
      RAGRUSS_CHECK(pool_stages.back() > 0, file.string()
                                                << ":" << i + 1
                                                << ": the first answer is not a workflow stage (sampling: stratified)");
    }
    chosen = with_context("finetune", [&] { return stratified_subset(pool_stages, budget, o.min_per_stage); });
  } else {
    chosen = even_subset(static_cast<std::int64_t>(pool.size()), budget);
  }
  std::vector<std::int64_t> rows = kept;
  for (auto j : chosen) rows.push_back(pool[static_cast<std::size_t>(j)]);
  std::sort(rows.begin(), rows.end());
  if (o.sampling == "stratified" || o.keep_first_queries) {
    std::map<int, int> per_stage;
    for (auto i : rows) ++per_stage[stages[static_cast<std::size_t>(i)]];
    std::string counts;
    for (const auto& [s, n] : per_stage)
      counts +=
          (counts.empty() ? "" : ", ") + (s > 0 ? wf.stage(s).name : std::string("other")) + " " + std::to_string(n);
    RAGRUSS_LOG(info, "finetune: " << o.sampling << " samples per stage: " << counts
                                   << (o.keep_first_queries ? "; first queries kept: " + std::to_string(kept.size())
                                                            : std::string()));
  }
  return rows;
}

TrainSummary run_pretrain_projector(const PretrainProjectorRequest& r, train::ProcessGroup& group) {
  const ProjectorTrainOptions& o = r.options;
  const bool writer = group.env().is_main();
  std::unique_ptr<RunManifest> manifest;
  if (writer) {
    manifest = std::make_unique<RunManifest>("pretrain-projector", r.out_dir, o.train.seed);
    manifest->write_config(config::to_yaml(o));
  }
  o.prompt.validate();
  const auto wf = dataset_workflow(r.dataset_dir, {});
  VlmModel m;
  load_llm_folder(r.llm_dir, o.llm, m);
  check_tokenizer_covers(*m.tokenizer, workflow_strings(wf), (r.llm_dir / kTokenizerFile).string());
  const auto f = features::FeatureFile::open(r.features_file);
  m.spec.projector = o.projector;
  resolve_projector(m.spec.projector, f, m, "pretrain-projector");
  m.spec.encoder_id = f.encoder_id();
  m.spec.patches = f.patches();
  m.spec.prompt = o.prompt;
  m.spec.conversation = o.conversation;
  torch::manual_seed(mix64(o.train.seed ^ 0x70726f6aULL));
  m.projector = Projector(m.spec.projector);
  m.projector->to(m.llm->device());
  for (auto& prm : m.llm->parameters()) prm.set_requires_grad(false);  // LLM frozen
  m.llm->eval();

  const fs::path train_file = r.dataset_dir / "b_train.jsonl", test_file = r.dataset_dir / "b_test.jsonl";
  std::vector<TokenizedSample> train_all, val_all;
  for (const auto& s : dataset::read_conversations(train_file)) train_all.push_back(tokenize_b(m, s));
  if (fs::exists(test_file))
    for (const auto& s : dataset::read_conversations(test_file)) val_all.push_back(tokenize_b(m, s));
  StepData d;
  d.train = select(train_all, o.train.max_samples);
  d.val = select(val_all, o.train.validation_samples);
  load_patches(d, f, m, train_file, test_file);
  TrainingProblem p = make_problem("pretrain-projector", m, d, o.train.micro_batch_size);
  p.fingerprint = fingerprint_of(
      {YAML::Dump(config::to_yaml(o)), sha256_file(train_file), f.encoder_id(), fs::absolute(r.llm_dir).string()});
  m.projector->train();
  TrainSummary summary;
  summary.trainable_parameters = count(p.parameters);
  summary.train = run_training(o.train, p, r.out_dir, group, r.stop_after_steps);
  if (writer && summary.train.complete) {
    save_vlm(r.out_dir, m, nullptr);
    manifest->add_input(train_file);
    manifest->add_input(r.features_file);
    manifest->add_input(r.llm_dir);
    for (const char* f2 : {kVlmSpecFile, kProjectorFile, "metrics.jsonl"}) manifest->add_output(r.out_dir / f2);
    manifest->info() = summary.train.to_json();
    manifest->info()["trainable_parameters"] = summary.trainable_parameters;
    manifest->info()["train_samples"] = p.train_samples;
    manifest->finish();
  }
  return summary;
}

TrainSummary run_finetune(const FinetuneRequest& r, train::ProcessGroup& group) {
  const FinetuneOptions& o = r.options;
  const bool writer = group.env().is_main();
  std::unique_ptr<RunManifest> manifest;
  if (writer) {
    manifest = std::make_unique<RunManifest>("finetune", r.out_dir, o.train.seed);
    manifest->write_config(config::to_yaml(o));
  }
  const auto wf = dataset_workflow(r.dataset_dir, {});
  VlmModel m;
  if (!r.init_dir.empty()) {
    m = load_vlm(r.init_dir, o.llm);
    RAGRUSS_CHECK(m.spec.adapter.empty(), r.init_dir.string()
                                              << ": already holds an adapter (give a pretrain-projector folder)");
    if (!r.llm_dir.empty()) load_llm_folder(r.llm_dir, o.llm, m);
  } else {
    RAGRUSS_CHECK(!r.llm_dir.empty(), "finetune: give --init (a pretrain-projector folder) or --llm");
    load_llm_folder(r.llm_dir, o.llm, m);
  }
  check_tokenizer_covers(*m.tokenizer, workflow_strings(wf), (m.llm_dir / kTokenizerFile).string());
  const auto f = open_features(r.features_file, m);
  if (r.init_dir.empty()) {
    m.spec.projector = o.projector;
    resolve_projector(m.spec.projector, f, m, "finetune");
    torch::manual_seed(mix64(o.train.seed ^ 0x70726f6aULL));
    m.projector = Projector(m.spec.projector);
    m.projector->to(m.llm->device());
    m.spec.encoder_id = f.encoder_id();
    m.spec.patches = f.patches();
  }
  for (auto& prm : m.llm->parameters()) prm.set_requires_grad(false);
  llm::LoraOptions lora = o.lora;
  if (lora.seed == 0) lora.seed = o.train.seed;
  with_context("finetune: lora", [&] { llm::apply_lora(m.llm, lora); });
  m.llm->set_precision(m.llm->precision());  // adapters in the model's precision
  for (auto& prm : m.projector->parameters()) prm.set_requires_grad(true);
  m.spec.prompt.validate();
  const std::string task = dataset::task_description(wf, m.spec.prompt);

  const fs::path train_file = r.dataset_dir / "c_train.jsonl", test_file = r.dataset_dir / "c_test.jsonl";
  std::vector<TokenizedSample> train_all, val_all;
  const auto train_json = dataset::read_conversations(train_file);
  for (std::size_t i = 0; i < train_json.size(); ++i)
    train_all.push_back(with_context(train_file.string() + ":" + std::to_string(i + 1), [&] {
      return tokenize_c(m, train_json[i], dataset::sample_k(train_json[i]), task);
    }));
  if (fs::exists(test_file)) {
    const auto test_json = dataset::read_conversations(test_file);
    for (auto i : even_subset(static_cast<std::int64_t>(test_json.size()), o.train.validation_samples)) {
      const auto& s = test_json[static_cast<std::size_t>(i)];
      val_all.push_back(tokenize_c(m, s, dataset::sample_k(s), task));
    }
  }
  StepData d;
  for (auto i : finetune_rows(train_json, wf, o, train_file)) d.train.push_back(train_all[static_cast<std::size_t>(i)]);
  d.val = std::move(val_all);
  load_patches(d, f, m, train_file, test_file);
  TrainingProblem p = make_problem("finetune", m, d, o.train.micro_batch_size);
  p.before_step = [&](std::uint64_t seed) { llm::reseed_lora_dropout(m.llm, seed); };
  p.fingerprint = fingerprint_of({YAML::Dump(config::to_yaml(o)), sha256_file(train_file), f.encoder_id(),
                                  fs::absolute(m.llm_dir).string(),
                                  r.init_dir.empty() ? "" : sha256_file(r.init_dir / kProjectorFile)});
  m.llm->train();
  m.projector->train();
  TrainSummary summary;
  summary.trainable_parameters = count(p.parameters);
  RAGRUSS_LOG(info, "finetune: " << p.train_samples << " samples, " << summary.trainable_parameters
                                 << " trainable parameters (projector + LoRA r " << lora.r << ")");
  summary.train = run_training(o.train, p, r.out_dir, group, r.stop_after_steps);
  if (writer && summary.train.complete) {
    m.llm->eval();
    save_vlm(r.out_dir, m, &lora);
    manifest->add_input(train_file);
    manifest->add_input(r.features_file);
    manifest->add_input(m.llm_dir);
    if (!r.init_dir.empty()) manifest->add_input(r.init_dir / kProjectorFile);
    for (const char* f2 : {kVlmSpecFile, kProjectorFile, kAdapterDir, "metrics.jsonl"})
      manifest->add_output(r.out_dir / f2);
    manifest->info() = summary.train.to_json();
    manifest->info()["trainable_parameters"] = summary.trainable_parameters;
    manifest->info()["train_samples"] = p.train_samples;
    manifest->finish();
  }
  return summary;
}

}  // namespace ragruss::vlm
