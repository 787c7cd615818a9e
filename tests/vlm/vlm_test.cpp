#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <array>
#include <map>
#include <set>
#include <sstream>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/rng.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/features/features.h"
#include "ragruss/llm/lora.h"
#include "ragruss/train/distributed.h"
#include "ragruss/vlm/answers.h"
#include "ragruss/vlm/steps.h"
#include "support/test_support.h"
#include "vlm/fixture.h"

namespace fs = std::filesystem;

namespace ragruss::vlm {
namespace {

using test::error_of;

TrainOptions quick_train(std::int64_t steps) {
  TrainOptions t;
  t.lr = 1e-2;
  t.batch_size = 4;
  t.micro_batch_size = 2;
  t.max_steps = steps;
  t.epochs = 1;
  t.validation_samples = 4;
  t.checkpoint_every_steps = 1;
  t.warmup_fraction = 0.0;
  return t;
}

train::ProcessGroup& single_process() {
  static train::ProcessGroup group(train::DistributedEnv{});
  return group;
}

VlmModel model_of(const testing::MiniWorld& w) {
  VlmModel m;
  load_llm_folder(w.llm, {}, m);
  m.spec.projector.input_dim = w.feature_dim;
  m.spec.projector.output_dim = static_cast<int>(m.llm->config().hidden_size);
  torch::manual_seed(3);
  m.projector = Projector(m.spec.projector);
  return m;
}

const testing::MiniWorld& world() {
  static testing::MiniWorld w;
  return w;
}

nlohmann::ordered_json first_test_sample(const testing::MiniWorld& w) {
  return dataset::read_conversations(w.dataset / "c_test.jsonl").at(0);
}

TEST(VlmSequence, VisualTokensLandAtThePlaceholdersInOrder) {
  const auto& w = world();
  VlmModel m = model_of(w);
  const auto sample = first_test_sample(w);
  const auto prompt = dataset::build_prompt(sample, 2, dataset::task_description(w.wf, m.spec.prompt), m.spec.prompt);
  // Frames in placeholder order: each context's two frames, then the query's.
  ASSERT_EQ(prompt.frames.size(), 6u);
  EXPECT_EQ(prompt.frames[0], sample["contexts"][0]["frames"][0].get<std::int64_t>());
  EXPECT_EQ(prompt.frames[3], sample["contexts"][1]["frames"][1].get<std::int64_t>());
  EXPECT_EQ(prompt.frames[4], sample["frames"][0].get<std::int64_t>());
  EXPECT_EQ(prompt.frames[5], sample["frames"][1].get<std::int64_t>());
  const auto conv = m.tokenize(prompt.conversations);
  ASSERT_EQ(conv.image_positions.size(), 6u);
  const auto f = features::FeatureFile::open(w.features);
  const at::Tensor patches = f.patch_tokens(prompt.frames);
  torch::NoGradGuard no_grad;
  const auto seq = m.splice(conv, patches);
  const std::int64_t P = w.patches;
  ASSERT_EQ(seq.embeds.size(0), static_cast<std::int64_t>(conv.input_ids.size()) + 6 * (P - 1));
  const at::Tensor projected = m.project(patches);
  for (std::int64_t k = 0; k < 6; ++k) {
    const std::int64_t at_pos = conv.image_positions[static_cast<std::size_t>(k)] + k * (P - 1);
    EXPECT_TRUE(torch::equal(seq.embeds.narrow(0, at_pos, P), projected[k])) << "image " << k;
    EXPECT_TRUE((seq.labels.narrow(0, at_pos, P) == llm::kIgnoreIndex).all().item<bool>());
  }
  // The token just before and after each slot is text, not a visual row.
  EXPECT_FALSE(torch::equal(seq.embeds[conv.image_positions[0] - 1], projected[0][P - 1]));
}

TEST(VlmSequence, PoolingAveragesThePatchGridBeforeTheProjector) {
  const auto& w = world();
  VlmModel m = model_of(w);
  torch::NoGradGuard no_grad;
  m.spec.projector.pool = 2;
  const at::Tensor patches = torch::randn({2, 16, w.feature_dim});  // a 4 x 4 grid, row-major
  const at::Tensor pooled = m.project(patches);
  ASSERT_EQ(pooled.sizes(), (std::vector<std::int64_t>{2, 4, m.spec.projector.output_dim}));
  // Token (r, c) of the 2 x 2 output is the mean of the grid's 2 x 2 block (r, c), then projected.
  const at::Tensor grid = patches.view({2, 4, 4, w.feature_dim});
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < 2; ++c) {
      const at::Tensor block = grid.narrow(1, 2 * r, 2).narrow(2, 2 * c, 2).mean({1, 2});
      EXPECT_TRUE(torch::allclose(pooled.select(1, 2 * r + c), m.projector->forward(block), 1e-5, 1e-6)) << r << c;
    }
  EXPECT_NE(error_of([&] {
              m.project(torch::randn({1, 3, w.feature_dim}));
            }).find("not a square grid"),
            std::string::npos);
}

TEST(VlmSequence, LabelsCoverOnlyTheSamplesOwnAnswers) {
  const auto& w = world();
  VlmModel m = model_of(w);
  const auto sample = first_test_sample(w);
  const auto prompt = dataset::build_prompt(sample, 2, dataset::task_description(w.wf, m.spec.prompt), m.spec.prompt);
  // The contexts' answers are prompt text of the first human turn.
  EXPECT_NE(prompt.conversations[0]["value"].get<std::string>().find("Stage: " +
                                                                     sample["contexts"][0]["stage"].get<std::string>()),
            std::string::npos);
  ASSERT_EQ(prompt.conversations.size(), 6u);
  const auto conv = m.tokenize(prompt.conversations);
  std::vector<std::vector<std::int64_t>> runs;
  for (std::size_t i = 0; i < conv.labels.size(); ++i) {
    if (conv.labels[i] == llm::kIgnoreIndex) continue;
    if (i == 0 || conv.labels[i - 1] == llm::kIgnoreIndex) runs.emplace_back();
    runs.back().push_back(conv.labels[i]);
    EXPECT_EQ(conv.labels[i], conv.input_ids[i]);
  }
  ASSERT_EQ(runs.size(), 3u);
  for (int a = 0; a < 3; ++a) {
    auto expected = m.tokenizer->encode_plain(sample["conversations"][2 * a + 1]["value"].get<std::string>());
    expected.push_back(m.tokenizer->eos_id());
    EXPECT_EQ(runs[static_cast<std::size_t>(a)], expected) << "answer " << a;
  }
}

TEST(VlmAnswers, ParsingAcceptsExactNamesOnly) {
  const auto& wf = world().wf;
  EXPECT_EQ(parse_stage(" Examine CCA proximal.", wf), 1);
  EXPECT_EQ(parse_stage("Return completed", wf), 6);
  EXPECT_EQ(parse_stage("Return complete", wf), 0);
  EXPECT_EQ(parse_stage("", wf), 0);
  EXPECT_EQ(parse_api("tracking backward", wf), wf.api_index("tracking backward"));
  EXPECT_EQ(parse_api("tracking back", wf), -1);
}

TEST(VlmTraining, ProjectorPretrainingTrainsOnlyTheProjector) {
  const auto& w = world();
  test::TempDir out;
  const std::string llm_hash = sha256_file(w.llm / "model.safetensors");
  PretrainProjectorRequest r;
  r.dataset_dir = w.dataset;
  r.features_file = w.features;
  r.llm_dir = w.llm;
  r.out_dir = out / "proj";
  r.options.train = quick_train(3);
  const auto s = run_pretrain_projector(r, single_process());
  EXPECT_EQ(s.train.steps, 3);
  EXPECT_TRUE(s.train.complete);
  VlmModel fresh = model_of(w);
  std::int64_t projector_params = 0;
  for (const auto& p : fresh.projector->parameters()) projector_params += p.numel();
  EXPECT_EQ(s.trainable_parameters, projector_params);
  EXPECT_EQ(sha256_file(w.llm / "model.safetensors"), llm_hash);
  VlmModel loaded = load_vlm(out / "proj");
  EXPECT_EQ(loaded.spec.encoder_id, "encoder-a");
  EXPECT_TRUE(loaded.spec.adapter.empty());
  // Trained: the projector differs from its initialisation with the step's seed.
  torch::manual_seed(mix64(r.options.train.seed ^ 0x70726f6aULL));
  Projector init(loaded.spec.projector);
  EXPECT_FALSE(torch::equal(init->fc1->weight, loaded.projector->fc1->weight));
  EXPECT_TRUE(fs::exists(out / "proj" / "manifest.json"));
}

FinetuneRequest finetune_request(const testing::MiniWorld& w, const fs::path& out, std::int64_t steps) {
  FinetuneRequest r;
  r.dataset_dir = w.dataset;
  r.features_file = w.features;
  r.llm_dir = w.llm;
  r.out_dir = out;
  r.options.train = quick_train(steps);
  r.options.lora.r = 4;
  r.options.lora.alpha = 8;
  r.options.lora.dropout = 0.1;  // the masks must replay on resume too
  return r;
}

TEST(VlmTraining, FinetuneKeepsTheBaseAndResumesToTheSameWeights) {
  const auto& w = world();
  test::TempDir out;
  const auto whole = run_finetune(finetune_request(w, out / "whole", 4), single_process());
  EXPECT_TRUE(whole.train.complete);
  EXPECT_GT(whole.train.first_validation_loss, 0.0);
  // Killed after 2 steps, then resumed.
  const auto part = [&] {
    auto r = finetune_request(w, out / "resumed", 4);
    r.stop_after_steps = 2;
    return run_finetune(r, single_process());
  }();
  EXPECT_FALSE(part.train.complete);
  EXPECT_FALSE(fs::exists(out / "resumed" / "manifest.json"));
  const auto rest = run_finetune(finetune_request(w, out / "resumed", 4), single_process());
  EXPECT_TRUE(rest.train.resumed);
  EXPECT_EQ(read_text_file(out / "whole" / kProjectorFile), read_text_file(out / "resumed" / kProjectorFile));
  EXPECT_EQ(read_text_file(out / "whole" / "adapter" / "adapter_model.safetensors"),
            read_text_file(out / "resumed" / "adapter" / "adapter_model.safetensors"));
  // The resumed run reports what the uninterrupted one does (the manifest's info, every metrics
  // record), apart from how long it took and that it resumed.
  const auto report = [](nlohmann::json j) {
    for (const char* k : {"seconds", "tokens_per_second", "samples_per_second", "resumed"}) j.erase(k);
    return j;
  };
  const auto records = [](const fs::path& file) {
    std::string out;
    std::istringstream in(read_text_file(file));
    for (std::string line; std::getline(in, line);) {
      auto j = nlohmann::json::parse(line);
      j.erase("tokens_per_second");
      out += j.dump() + "\n";
    }
    return out;
  };
  EXPECT_EQ(report(rest.train.to_json()), report(whole.train.to_json()));
  EXPECT_EQ(records(out / "resumed" / "metrics.jsonl"), records(out / "whole" / "metrics.jsonl"));
  {  // killed after the last checkpoint, before the outputs: the rerun trains nothing, reports the same
    fs::remove(out / "resumed" / "manifest.json");
    const auto again = run_finetune(finetune_request(w, out / "resumed", 4), single_process());
    EXPECT_EQ(report(again.train.to_json()), report(whole.train.to_json()));
  }

  // The base weights are bit-identical; the adapter round-trips through the PEFT files.
  VlmModel tuned = load_vlm(out / "whole");
  auto base = llm::load_llama(w.llm);
  auto base_params = base->named_parameters();
  std::int64_t adapters = 0;
  for (const auto& p : tuned.llm->named_parameters()) {
    if (p.key().find("lora_") != std::string::npos) {
      ++adapters;
      continue;
    }
    ASSERT_TRUE(base_params.contains(p.key())) << p.key();
    EXPECT_TRUE(torch::equal(p.value(), base_params[p.key()])) << p.key();
  }
  EXPECT_EQ(adapters, 2 * 7 * 2);  // A and B, 7 projections, 2 layers
  const auto cfg = llm::read_lora_config(out / "whole" / "adapter");
  EXPECT_EQ(cfg.r, 4);
  const auto saved = checkpoint::read_safetensors(out / "whole" / "adapter" / "adapter_model.safetensors");
  bool trained = false;
  for (const auto& [key, t] : saved.tensors) {
    EXPECT_EQ(key.rfind("base_model.model.", 0), 0u) << key;
    if (key.find("lora_B") != std::string::npos) trained = trained || t.abs().sum().item<double>() > 0;
  }
  EXPECT_TRUE(trained);

  // Resuming with other options is refused.
  auto other = finetune_request(w, out / "whole_other", 4);
  (void)other;
  auto changed = finetune_request(w, out / "resumed", 4);
  changed.options.train.lr = 5e-3;
  fs::remove(out / "resumed" / "manifest.json");
  EXPECT_NE(error_of([&] { run_finetune(changed, single_process()); }).find("written with other options"),
            std::string::npos);
}

TEST(VlmTraining, StratifiedSubsetKeepsEveryStagesShareWhateverItsRunsLookLike) {
  // 100 windows: stage 6 in five runs of 2, which a stride of 4 steps over entirely.
  std::vector<int> labels;
  for (int i = 0; i < 100; ++i) labels.push_back(i % 20 == 1 || i % 20 == 2 ? 6 : 1 + (i / 25));
  const auto count = [&](const std::vector<std::int64_t>& idx) {
    std::map<int, int> c;
    for (auto i : idx) ++c[labels[static_cast<std::size_t>(i)]];
    return c;
  };
  EXPECT_EQ(count(even_subset(100, 25))[6], 0);  // every 4th window: 0, 4, 8, ... misses 1, 2, 26, 27, ...
  const auto s = stratified_subset(labels, 25);
  ASSERT_EQ(s.size(), 25u);
  EXPECT_TRUE(std::is_sorted(s.begin(), s.end()));
  EXPECT_EQ(std::set<std::int64_t>(s.begin(), s.end()).size(), 25u);
  auto c = count(s);
  EXPECT_EQ(c[6], 2);                                                        // 10 of 100 windows: 2.5 of 25
  EXPECT_EQ(c[1], 5);                                                        // 21: 5.25
  for (int stage = 2; stage <= 4; ++stage) EXPECT_EQ(c[stage], 6) << stage;  // 23: 5.75, the largest remainders
  // A floor per stage, the rest in proportion.
  c = count(stratified_subset(labels, 25, 4));  // floors 20, the other 5 by the 17, 19, 19, 19, 6 left
  EXPECT_EQ(c[6], 5);
  EXPECT_EQ(c[1] + c[2] + c[3] + c[4], 20);
  c = count(stratified_subset(labels, 60, 12));  // a stage with fewer than the floor gives all it has
  EXPECT_EQ(c[6], 10);
  // All windows when the budget covers them; one error when the floors exceed it.
  EXPECT_EQ(stratified_subset(labels, 0).size(), 100u);
  EXPECT_EQ(stratified_subset(labels, 100, 3).size(), 100u);
  EXPECT_NE(error_of([&] { stratified_subset(labels, 20, 5); }).find("min_per_stage 5 over 5 stages"),
            std::string::npos);
}

TEST(VlmTraining, FinetuneStratifiedSamplingTrainsOnTheStratifiedWindows) {
  const auto& w = world();
  test::TempDir out;
  auto r = finetune_request(w, out / "strat", 1);
  r.options.train.max_samples = 8;
  r.options.sampling = "stratified";
  r.options.min_per_stage = 1;
  const auto summary = run_finetune(r, single_process());
  EXPECT_TRUE(summary.train.complete);
  const auto manifest = nlohmann::json::parse(read_text_file(out / "strat" / "manifest.json"));
  EXPECT_EQ(manifest["info"]["train_samples"], 8);
  EXPECT_NE(read_text_file(out / "strat" / "config.yaml").find("sampling: stratified"), std::string::npos);
  // min_per_stage without stratified sampling, and floors above the budget: one error each, nothing written.
  auto even = finetune_request(w, out / "even_floor", 1);
  even.options.min_per_stage = 2;
  EXPECT_NE(error_of([&] { run_finetune(even, single_process()); }).find("min_per_stage 2 needs sampling: stratified"),
            std::string::npos);
  EXPECT_FALSE(fs::exists(out / "even_floor" / "manifest.json"));
  auto floors = finetune_request(w, out / "floors", 1);
  floors.options.train.max_samples = 4;
  floors.options.sampling = "stratified";
  floors.options.min_per_stage = 4;
  EXPECT_NE(error_of([&] { run_finetune(floors, single_process()); }).find("asks for more than max_samples 4"),
            std::string::npos);
  EXPECT_FALSE(fs::exists(out / "floors" / "manifest.json"));
}

TEST(VlmTraining, KeepFirstQueriesTrainsOnEveryFirstQueryAndDrawsTheRestAsBefore) {
  const auto& w = world();
  const fs::path file = w.dataset / "c_train.jsonl";
  auto samples = dataset::read_conversations(file);
  const auto n = static_cast<std::int64_t>(samples.size());
  ASSERT_GT(n, 40);
  FinetuneOptions o;
  o.train.max_samples = 12;
  EXPECT_EQ(finetune_rows(samples, w.wf, o, file), even_subset(n, 12));
  // A file without first queries (the mini world's dataset has no start windows): one error naming it.
  o.keep_first_queries = true;
  EXPECT_NE(error_of([&] {
              finetune_rows(samples, w.wf, o, file);
            }).find(file.string() + ": finetune: keep_first_queries: no sample without a previous stage"),
            std::string::npos);
  // Five first queries, three of them in a row, which every n-th window steps over.
  const std::vector<std::int64_t> first = {1, 2, 3, 17, 30};
  for (auto i : first) samples[static_cast<std::size_t>(i)]["previous_stage"] = "No previous stage";
  std::vector<std::int64_t> others;
  for (std::int64_t i = 0; i < n; ++i)
    if (std::find(first.begin(), first.end(), i) == first.end()) others.push_back(i);
  const auto kept_in = [&](const std::vector<std::int64_t>& rows) {
    return std::count_if(first.begin(), first.end(),
                         [&](std::int64_t i) { return std::find(rows.begin(), rows.end(), i) != rows.end(); });
  };
  o.keep_first_queries = false;
  EXPECT_EQ(finetune_rows(samples, w.wf, o, file), even_subset(n, 12));  // the switch off: the same rows
  EXPECT_LT(kept_in(even_subset(n, 12)), 5);
  o.keep_first_queries = true;
  for (const std::string sampling : {"even", "stratified"}) {
    o.sampling = sampling;
    const auto rows = finetune_rows(samples, w.wf, o, file);
    ASSERT_EQ(rows.size(), 12u) << sampling;
    EXPECT_TRUE(std::is_sorted(rows.begin(), rows.end())) << sampling;
    EXPECT_EQ(kept_in(rows), 5) << sampling;
    if (sampling == "even") {  // the other 7: every n-th of the rest
      std::vector<std::int64_t> expected = first;
      for (auto j : even_subset(static_cast<std::int64_t>(others.size()), 7))
        expected.push_back(others[static_cast<std::size_t>(j)]);
      std::sort(expected.begin(), expected.end());
      EXPECT_EQ(rows, expected);
    }
  }
  // No budget: every sample once; a budget the first queries fill: one error.
  o.train.max_samples = 0;
  EXPECT_EQ(finetune_rows(samples, w.wf, o, file).size(), static_cast<std::size_t>(n));
  o.train.max_samples = 5;
  EXPECT_NE(error_of([&] {
              finetune_rows(samples, w.wf, o, file);
            }).find("the 5 samples without a previous stage fill train.max_samples 5"),
            std::string::npos);
  // finetune takes the option from its config and stops before training on a file without first queries.
  test::TempDir out;
  auto r = finetune_request(w, out / "first", 1);
  r.options.keep_first_queries = true;
  EXPECT_NE(error_of([&] { run_finetune(r, single_process()); }).find("keep_first_queries: no sample"),
            std::string::npos);
  EXPECT_FALSE(fs::exists(out / "first" / "manifest.json"));
}

TEST(VlmAnswers, EvalAnswersCountsUnparsableAnswersWithoutFailing) {
  const auto& w = world();
  test::TempDir out;
  run_finetune(finetune_request(w, out / "model", 2), single_process());
  EvalAnswersRequest r;
  r.model_dir = out / "model";
  r.dataset_dir = w.dataset;
  r.features_file = w.features;
  r.out_dir = out / "answers";
  r.options.k = {0, 2};
  r.options.max_samples = 3;
  r.options.max_new_tokens = 4;
  const auto result = run_eval_answers(r);
  for (const char* k : {"0", "2", "0+constrained", "2+constrained"}) {
    const auto& a = result["k"][k]["overall"];
    EXPECT_EQ(a["samples"].get<int>(), 3);
    for (const char* m : {"stage", "next_api", "invalid"}) {
      EXPECT_GE(a[m].get<double>(), 0.0);
      EXPECT_LE(a[m].get<double>(), 1.0);
    }
  }
  // Constrained decoding never answers outside the workflow.
  EXPECT_EQ(result["k"]["2+constrained"]["overall"]["invalid"].get<double>(), 0.0);
  EXPECT_EQ(result["k"]["0+constrained"]["overall"]["invalid"].get<double>(), 0.0);
  const std::string generations = read_text_file(out / "answers" / "generations.jsonl");
  EXPECT_EQ(std::count(generations.begin(), generations.end(), '\n'), 12);  // 3 samples x (2 k) x (2 decodings)
  EXPECT_NE(read_text_file(out / "answers" / "answers.md").find("| k | stage |"), std::string::npos);
  // The answers against the top-1 context: each line names the prompt's first context's stage, and
  // the k >= 1 rows count what the lines say (k = 0 has no context and no such block).
  {
    std::map<std::string, std::string> first_context;
    for (const auto& s : dataset::read_conversations(w.dataset / "c_test.jsonl"))
      first_context[s["id"].get<std::string>()] = s["contexts"][0]["stage"].get<std::string>();
    std::map<std::string, std::array<std::int64_t, 5>> count;  // n, follows, right, right|right, right|wrong
    std::istringstream lines(generations);
    for (std::string line; std::getline(lines, line);) {
      const auto g = nlohmann::json::parse(line);
      const std::string label =
          std::to_string(g["k"].get<int>()) + (g["decoding"] == "free" ? "" : "+" + g["decoding"].get<std::string>());
      if (g["k"] == 0) {
        EXPECT_EQ(g["top1_context_stage"], "");
        continue;
      }
      const std::string ctx = g["top1_context_stage"], truth = g["stage"], answer = g["parsed_stage"];
      EXPECT_EQ(ctx, first_context.at(g["id"].get<std::string>()));
      auto& c = count[label];
      ++c[0];
      c[1] += answer == ctx;
      c[2] += ctx == truth;
      c[3] += ctx == truth && answer == truth;
      c[4] += ctx != truth && answer == truth;
    }
    ASSERT_EQ(count.size(), 2u);
    for (const auto& [label, c] : count) {
      const auto& j = result["k"][label]["top1_context"];
      EXPECT_EQ(j["samples"].get<std::int64_t>(), c[0]) << label;
      EXPECT_DOUBLE_EQ(j["follows"].get<double>(), static_cast<double>(c[1]) / c[0]) << label;
      EXPECT_EQ(j["context_right"]["samples"].get<std::int64_t>(), c[2]) << label;
      EXPECT_EQ(j["context_wrong"]["samples"].get<std::int64_t>(), c[0] - c[2]) << label;
      if (c[2]) EXPECT_DOUBLE_EQ(j["context_right"]["stage"].get<double>(), static_cast<double>(c[3]) / c[2]);
      if (c[0] > c[2])
        EXPECT_DOUBLE_EQ(j["context_wrong"]["stage"].get<double>(), static_cast<double>(c[4]) / (c[0] - c[2]));
    }
    EXPECT_FALSE(result["k"]["0"].contains("top1_context"));
    EXPECT_NE(read_text_file(out / "answers" / "answers.md").find("| k | follows top-1 |"), std::string::npos);
  }
  // per_stage sampling: the same number of windows from every stage the test split holds (all of a
  // stage with fewer), chosen before any answer.
  {
    const auto test = dataset::read_conversations(w.dataset / "c_test.jsonl");
    std::map<std::string, std::int64_t> have;
    for (const auto& s : test) ++have[s["conversations"][1]["value"].get<std::string>()];
    EvalAnswersRequest per = r;
    per.out_dir = out / "answers_per_stage";
    per.options.k = {0};
    per.options.decodings = {"free"};
    per.options.sampling = "per_stage";
    per.options.max_samples = 2 * static_cast<std::int64_t>(have.size());
    const auto res = run_eval_answers(per);
    std::int64_t total = 0;
    for (const auto& [stage, n] : have) {
      const std::int64_t want = std::min<std::int64_t>(2, n);
      EXPECT_EQ(res["k"]["0"]["per_stage"][stage]["samples"].get<std::int64_t>(), want) << stage;
      total += want;
    }
    EXPECT_EQ(res["samples"].get<std::int64_t>(), total);
    EXPECT_NE(read_text_file(per.out_dir / "answers.md").find("up to 2 per stage"), std::string::npos);
    EXPECT_NE(error_of([] { config::load<EvalAnswersOptions>("", {"sampling=by_subject"}); }).find("sampling"),
              std::string::npos);
  }
  // Consistent decoding: the constrained stage answers, the explanation right exactly where the stage
  // is, and the API at least there (dataset C's answers are the workflow's for each stage; stages
  // share APIs, not explanations).
  {
    EvalAnswersRequest c = r;
    c.out_dir = out / "answers_consistent";
    c.options.decodings = {"consistent"};
    const auto res = run_eval_answers(c);
    for (const char* k : {"0+consistent", "2+consistent"}) {
      const auto& a = res["k"][k]["overall"];
      EXPECT_EQ(a["invalid"].get<double>(), 0.0) << k;
      EXPECT_DOUBLE_EQ(a["explanation"].get<double>(), a["stage"].get<double>()) << k;
      EXPECT_GE(a["next_api"].get<double>(), a["stage"].get<double>()) << k;
    }
    EXPECT_DOUBLE_EQ(res["k"]["2+consistent"]["overall"]["stage"].get<double>(),
                     result["k"]["2+constrained"]["overall"]["stage"].get<double>());
    EXPECT_NE(read_text_file(c.out_dir / "generations.jsonl").find("\"decoding\":\"consistent\""), std::string::npos);
  }
  // A dataset whose recipe holds back stage entries (label_delay_steps): beside the rule score, the
  // accuracy without the test windows on such a stage's first frame (previous stage another), as the
  // generated lines give it; a recipe without the delay has no such block.
  {
    EXPECT_FALSE(result["k"]["0"].contains("away_from_delayed_entries"));
    const fs::path delayed = out / "delayed_dataset";
    fs::copy(w.dataset, delayed, fs::copy_options::recursive);
    const std::string recipe = read_text_file(delayed / "recipe.yaml");
    const auto at = recipe.find("label_delay_steps: {}");
    ASSERT_NE(at, std::string::npos);
    write_file_atomic(delayed / "recipe.yaml",
                      recipe.substr(0, at) + "label_delay_steps: {Examine CCA distal: 1, Examine bifurcation: 1}" +
                          recipe.substr(at + std::string("label_delay_steps: {}").size()));
    EvalAnswersRequest d = r;
    d.dataset_dir = delayed;
    d.out_dir = out / "answers_delayed";
    d.options.k = {0};
    d.options.decodings = {"free"};
    d.options.max_samples = 0;
    const auto res = run_eval_answers(d);
    std::map<std::string, nlohmann::ordered_json> by_id;
    for (const auto& t : dataset::read_conversations(delayed / "c_test.jsonl")) by_id[t["id"].get<std::string>()] = t;
    std::int64_t entries = 0;
    std::map<std::string, std::pair<std::int64_t, std::int64_t>> away;  // stage -> (right, n)
    std::istringstream lines(read_text_file(d.out_dir / "generations.jsonl"));
    for (std::string line; std::getline(lines, line);) {
      const auto g = nlohmann::json::parse(line);
      const auto& t = by_id.at(g["id"].get<std::string>());
      const std::string stage = t["stage"];
      if ((stage == "Examine CCA distal" || stage == "Examine bifurcation") && t["previous_stage"] != stage) {
        ++entries;
        continue;
      }
      away[stage].first += g["parsed_stage"] == stage;
      ++away[stage].second;
    }
    ASSERT_GT(entries, 0);
    double macro = 0.0;
    for (const auto& [stage, c] : away) macro += static_cast<double>(c.first) / static_cast<double>(c.second);
    macro /= static_cast<double>(away.size());
    const auto& a = res["k"]["0"]["away_from_delayed_entries"];
    EXPECT_EQ(a["excluded"].get<std::int64_t>(), entries);
    EXPECT_NEAR(a["stage"].get<double>(), macro, 1e-12);
    EXPECT_NE(
        read_text_file(d.out_dir / "answers.md").find("hold back the entry of Examine CCA distal, Examine bifurcation"),
        std::string::npos);
  }
  // A first context whose stage the workflow lacks is one clear error naming the file and sample,
  // before anything is written.
  {
    const fs::path bad = out / "bad_dataset";
    fs::copy(w.dataset, bad, fs::copy_options::recursive);
    auto test = dataset::read_conversations(bad / "c_test.jsonl");
    std::string text;
    for (auto& s : test) {
      s["contexts"][0]["stage"] = "Examine the moon";
      text += s.dump() + "\n";
    }
    write_file_atomic(bad / "c_test.jsonl", text);
    EvalAnswersRequest b = r;
    b.dataset_dir = bad;
    b.out_dir = out / "answers_bad";
    const std::string msg = error_of([&] { run_eval_answers(b); });
    EXPECT_NE(msg.find("c_test.jsonl: sample "), std::string::npos) << msg;
    EXPECT_NE(msg.find("contexts[0].stage: expected one of the workflow's stages"), std::string::npos) << msg;
    EXPECT_FALSE(fs::exists(b.out_dir / "answers.json"));
  }
  // k above the contexts present is one clear error.
  r.options.k = {3};
  r.out_dir = out / "answers3";
  EXPECT_NE(error_of([&] { run_eval_answers(r); }).find("3 contexts asked for"), std::string::npos);
  r.options.k = {0};
  r.options.decodings = {"beam"};
  EXPECT_NE(error_of([&] { run_eval_answers(r); }).find("decodings: \"beam\" is not a decoding"), std::string::npos);
}

TEST(VlmTraining, GenerationAnswersEveryTurnWithTheCache) {
  const auto& w = world();
  VlmModel m = model_of(w);
  m.llm->eval();
  const auto sample = first_test_sample(w);
  const auto prompt = dataset::build_prompt(sample, 1, "", m.spec.prompt);
  const auto f = features::FeatureFile::open(w.features);
  const auto gen = generate_turns(m, prompt.conversations, f.patch_tokens(prompt.frames), 3);
  ASSERT_EQ(gen.texts.size(), 3u);
  EXPECT_EQ(gen.prompt_tokens,
            static_cast<std::int64_t>(
                m.tokenize(nlohmann::ordered_json::array({prompt.conversations[0], {{"from", "gpt"}, {"value", ""}}}))
                    .input_ids.size()) +
                4 * (w.patches - 1));
  for (const auto& t : gen.tokens) EXPECT_LE(t.size(), 3u);
  // The prefix cache: the first prompt fills it, a later one reuses it, and the answers are the same.
  PrefixCache prefix;
  const auto first = generate_turns(m, prompt.conversations, f.patch_tokens(prompt.frames), 3, &prefix);
  EXPECT_EQ(first.reused_tokens, 0);
  EXPECT_GT(prefix.length(), 0);
  const auto other =
      dataset::build_prompt(dataset::read_conversations(w.dataset / "c_test.jsonl").at(3), 1, "", m.spec.prompt);
  const auto second = generate_turns(m, other.conversations, f.patch_tokens(other.frames), 3, &prefix);
  const auto plain = generate_turns(m, other.conversations, f.patch_tokens(other.frames), 3);
  EXPECT_GT(second.reused_tokens, 0);
  EXPECT_EQ(second.reused_tokens, prefix.length());
  EXPECT_EQ(second.tokens, plain.tokens);
  EXPECT_EQ(first.tokens, gen.tokens);
}

TEST(VlmAnswers, ProjectedFrameCacheKeepsDatabaseFramesByIdLeastRecentlyUsedFirstOut) {
  const auto& w = world();
  VlmModel m = model_of(w);
  const auto f = features::FeatureFile::open(w.features);
  const at::Tensor patches = f.patch_tokens({0, 1, 2});
  ProjectedFrameCache cache(2);
  std::int64_t hits = -1;
  // Query frames (id < 0) are projected together and never kept; database frames one by one.
  const at::Tensor first = cache.project(m, {-1, -2, 7}, patches, &hits);
  EXPECT_EQ(hits, 0);
  EXPECT_EQ(cache.size(), 1u);
  EXPECT_TRUE(torch::equal(first.narrow(0, 0, 2), m.project(patches.narrow(0, 0, 2))));
  EXPECT_TRUE(torch::equal(first[2], m.project(patches.narrow(0, 2, 1))[0]));
  // A held frame comes back from the cache, with the same bits, whatever patches are passed for it.
  const at::Tensor again = cache.project(m, {7, 8}, torch::stack({patches[1], patches[0]}), &hits);
  EXPECT_EQ(hits, 1);
  EXPECT_TRUE(torch::equal(again[0], first[2]));
  EXPECT_EQ(cache.size(), 2u);
  // Using 7 again makes 8 the least recently used: a new frame evicts it.
  cache.project(m, {7}, patches.narrow(0, 2, 1), &hits);  // 7 is now the most recent
  EXPECT_EQ(hits, 1);
  cache.project(m, {9}, patches.narrow(0, 0, 1), &hits);  // evicts 8
  EXPECT_EQ(hits, 0);
  EXPECT_EQ(cache.size(), 2u);
  cache.project(m, {7, 9}, patches.narrow(0, 0, 2), &hits);
  EXPECT_EQ(hits, 2);
  cache.project(m, {8}, patches.narrow(0, 0, 1), &hits);
  EXPECT_EQ(hits, 0);
  EXPECT_EQ(cache.hits(), 4u);
  EXPECT_EQ(cache.misses(), 4u);  // 7, 8, 9, 8 again
  // Capacity 0 keeps nothing; clear() empties.
  ProjectedFrameCache none(0);
  none.project(m, {1}, patches.narrow(0, 0, 1), &hits);
  none.project(m, {1}, patches.narrow(0, 0, 1), &hits);
  EXPECT_EQ(hits, 0);
  EXPECT_EQ(none.size(), 0u);
  cache.clear();
  EXPECT_EQ(cache.size(), 0u);
  EXPECT_NE(error_of([&] {
              cache.project(m, {1, 2}, patches, nullptr);
            }).find("2 frame ids for patch tokens of shape"),
            std::string::npos);
}

TEST(VlmAnswers, WorkflowChoicesFollowTheStageOrder) {
  const auto& wf = world().wf;
  const auto none = workflow_choices(wf, 0);
  ASSERT_EQ(none.size(), 3u);
  EXPECT_EQ(none[0].size(), static_cast<std::size_t>(wf.stage_count()));
  EXPECT_TRUE(none[1].empty());  // the explanation stays free
  EXPECT_EQ(none[2].size(), wf.apis().size());
  EXPECT_EQ(workflow_choices(wf, 3)[0], (TurnChoices{wf.stage(3).name, wf.stage(4).name}));
  EXPECT_EQ(workflow_choices(wf, wf.stage_count())[0], (TurnChoices{wf.stage(wf.stage_count()).name}));
  EXPECT_NE(error_of([&] { workflow_choices(wf, wf.stage_count() + 1); }).find("not a stage of the workflow"),
            std::string::npos);
  // same_motion_back (consistent-back): also the stage before where it moves the probe as the previous
  // one does; the carotid workflow's CCA proximal -> distal -> bifurcation, and nowhere else.
  ASSERT_TRUE(wf.same_motion_as_next(1) && wf.same_motion_as_next(2) && !wf.same_motion_as_next(3));
  EXPECT_EQ(workflow_choices(wf, 1, true)[0], (TurnChoices{wf.stage(1).name, wf.stage(2).name}));
  EXPECT_EQ(workflow_choices(wf, 2, true)[0], (TurnChoices{wf.stage(1).name, wf.stage(2).name, wf.stage(3).name}));
  EXPECT_EQ(workflow_choices(wf, 3, true)[0], (TurnChoices{wf.stage(2).name, wf.stage(3).name, wf.stage(4).name}));
  EXPECT_EQ(workflow_choices(wf, 4, true)[0], workflow_choices(wf, 4)[0]);
  for (int s = 4; s <= wf.stage_count(); ++s)
    EXPECT_EQ(workflow_choices(wf, s, true)[0], workflow_choices(wf, s)[0]) << s;
  EXPECT_EQ(workflow_choices(wf, 0, true), none);
  EXPECT_EQ(workflow_choices(wf, 2, true)[2], none[2]);
}

TEST(VlmAnswers, ConstrainedDecodingEndsOnAnAllowedAnswer) {
  // An untrained-enough model (two fine-tuning steps) answers free text; constrained, every stage and
  // API answer is exactly one allowed name, encoded as the answers were tuned.
  const auto& w = world();
  VlmModel m = model_of(w);
  m.llm->eval();
  const auto f = features::FeatureFile::open(w.features);
  const auto samples = dataset::read_conversations(w.dataset / "c_test.jsonl");
  for (std::size_t i = 0; i < std::min<std::size_t>(4, samples.size()); ++i) {
    const auto prompt = dataset::build_prompt(samples[i], 1, "", m.spec.prompt);
    const int previous = w.wf.find_stage(samples[i].value("previous_stage", std::string()));
    const auto choices = workflow_choices(w.wf, previous);
    const auto gen = generate_turns(m, prompt.conversations, f.patch_tokens(prompt.frames), 2, nullptr, &choices);
    ASSERT_EQ(gen.texts.size(), 3u);
    for (std::size_t q : {0u, 2u}) {
      const auto& allowed = choices[q];
      EXPECT_NE(std::find(allowed.begin(), allowed.end(), gen.texts[q]), allowed.end()) << gen.texts[q];
      EXPECT_EQ(gen.tokens[q], m.tokenizer->encode_plain(gen.texts[q]));
    }
    EXPECT_LE(gen.tokens[1].size(), 2u);  // the free turn keeps max_new_tokens
    EXPECT_GT(parse_stage(gen.texts[0], w.wf), 0);
    EXPECT_GE(parse_api(gen.texts[2], w.wf), 0);
  }
}

TEST(VlmAnswers, ConsistentDecodingGivesTheAnsweredStagesExplanationAndApi) {
  // The same barely tuned model: consistent, the stage is one the order allows and the explanation and
  // API are exactly the ones the workflow gives that stage, so the three answers never contradict.
  const auto& w = world();
  VlmModel m = model_of(w);
  m.llm->eval();
  const auto f = features::FeatureFile::open(w.features);
  const auto samples = dataset::read_conversations(w.dataset / "c_test.jsonl");
  int free_disagreements = 0;
  for (std::size_t i = 0; i < std::min<std::size_t>(4, samples.size()); ++i) {
    const auto prompt = dataset::build_prompt(samples[i], 1, "", m.spec.prompt);
    const int previous = w.wf.find_stage(samples[i].value("previous_stage", std::string()));
    const at::Tensor visual = m.project(f.patch_tokens(prompt.frames));
    const auto gen =
        generate_answers(m, w.wf, prompt.conversations, visual, 2, nullptr, Decoding::consistent, previous);
    ASSERT_EQ(gen.texts.size(), 3u);
    const int stage = parse_stage(gen.texts[0], w.wf);
    ASSERT_GT(stage, 0) << gen.texts[0];
    const auto allowed = workflow_choices(w.wf, previous)[0];
    EXPECT_NE(std::find(allowed.begin(), allowed.end(), gen.texts[0]), allowed.end()) << gen.texts[0];
    EXPECT_EQ(gen.texts[1], w.wf.stage(stage).explanation);
    EXPECT_EQ(gen.texts[2], w.wf.stage(stage).next_api);
    EXPECT_EQ(gen.tokens[2], m.tokenizer->encode_plain(w.wf.stage(stage).next_api));
    // Constrained alone leaves the explanation free (2 new tokens at most here): it is not the stage's.
    const auto constrained =
        generate_answers(m, w.wf, prompt.conversations, visual, 2, nullptr, Decoding::constrained, previous);
    EXPECT_EQ(constrained.texts[0], gen.texts[0]);  // turn 0 is decoded the same way
    free_disagreements += constrained.texts[1] != w.wf.stage(stage).explanation;
    // consistent-back: a stage of the wider set, and again the workflow's explanation and API for it.
    const auto back =
        generate_answers(m, w.wf, prompt.conversations, visual, 2, nullptr, Decoding::consistent_back, previous);
    const int back_stage = parse_stage(back.texts[0], w.wf);
    const auto wider = workflow_choices(w.wf, previous, true)[0];
    EXPECT_NE(std::find(wider.begin(), wider.end(), back.texts[0]), wider.end()) << back.texts[0];
    ASSERT_GT(back_stage, 0);
    EXPECT_EQ(back.texts[1], w.wf.stage(back_stage).explanation);
    EXPECT_EQ(back.texts[2], w.wf.stage(back_stage).next_api);
  }
  EXPECT_GT(free_disagreements, 0);
  EXPECT_EQ(parse_decoding("consistent"), Decoding::consistent);
  EXPECT_STREQ(decoding_name(parse_decoding("constrained")), "constrained");
  EXPECT_EQ(parse_decoding("consistent-back"), Decoding::consistent_back);
  EXPECT_STREQ(decoding_name(Decoding::consistent_back), "consistent-back");
  EXPECT_NE(error_of([] {
              parse_decoding("greedy");
            }).find("not a decoding (free, constrained, consistent, consistent-back)"),
            std::string::npos);
}

TEST(VlmBadInput, OneClearErrorEach) {
  const auto& w = world();
  test::TempDir out;
  // Features of another encoder or width than the projector takes.
  {
    PretrainProjectorRequest r;
    r.dataset_dir = w.dataset;
    r.features_file = w.features;
    r.llm_dir = w.llm;
    r.out_dir = out / "proj";
    r.options.train = quick_train(1);
    run_pretrain_projector(r, single_process());
    auto ft = finetune_request(w, out / "ft_enc", 1);
    ft.init_dir = out / "proj";
    ft.llm_dir.clear();
    ft.features_file = w.other_features("encoder-b", w.feature_dim);
    EXPECT_NE(error_of([&] { run_finetune(ft, single_process()); }).find("another encoder"), std::string::npos);
    ft.features_file = w.other_features("encoder-a", w.feature_dim + 1);
    ft.out_dir = out / "ft_width";
    EXPECT_NE(error_of([&] { run_finetune(ft, single_process()); }).find("the projector takes"), std::string::npos);
    EXPECT_FALSE(fs::exists(out / "ft_width" / kVlmSpecFile));
    EXPECT_FALSE(fs::exists(out / "ft_width" / "manifest.json"));
  }
  // A LoRA target the model lacks.
  {
    auto ft = finetune_request(w, out / "ft_target", 1);
    ft.options.lora.target_modules = {"q_proj", "c_attn"};
    EXPECT_NE(error_of([&] { run_finetune(ft, single_process()); }).find("\"c_attn\" matches no projection"),
              std::string::npos);
  }
  // Contexts that name frames the features file lacks.
  {
    test::TempDir bad;
    fs::copy(w.dataset, bad / "ds");
    auto samples = dataset::read_conversations(bad / "ds" / "c_train.jsonl");
    samples[0]["contexts"][0]["frames"][1] = w.frames + 5;
    samples[0]["k"] = 2;
    std::string text;
    for (const auto& s : samples) text += s.dump() + "\n";
    test::write_text(bad / "ds" / "c_train.jsonl", text);
    auto ft = finetune_request(w, out / "ft_frames", 1);
    ft.dataset_dir = bad / "ds";
    EXPECT_NE(error_of([&] { run_finetune(ft, single_process()); }).find("is not in"), std::string::npos);
  }
  // A tokenizer that cannot encode the workflow's strings.
  {
    llm::TokenizerTrainOptions to;
    to.vocab_size = 16;
    to.byte_fallback = false;
    const auto tok = llm::train_tokenizer({"abc abd abe", "bcd cde def", "aaa bbb ccc"}, to);
    EXPECT_NE(error_of([&] {
                check_tokenizer_covers(tok, {"Examine CCA proximal"}, "tok.model");
              }).find("tok.model: cannot encode"),
              std::string::npos);
  }
}

}  // namespace
}  // namespace ragruss::vlm
