// The bundle from a miniature run's own models: export (merged and adapter packaging), load, the
// same answers as the run's models computed directly; every changed, missing or extra file refused
// with one error naming it; the parts read by /usr/bin/python3's torch, numpy and h5py.
#include "ragruss/bundle/bundle.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <functional>

#include "eval/fixture.h"
#include "ragruss/bundle/policy.h"
#include "ragruss/bundle/request.h"
#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/fileio.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/dataset/prompt.h"
#include "ragruss/demo/stages.h"
#include "ragruss/eval/closed_loop.h"
#include "ragruss/features/features.h"
#include "ragruss/rag/database.h"
#include "ragruss/rag/retriever.h"
#include "ragruss/rag/steps.h"
#include "ragruss/rag/train_retriever.h"
#include "ragruss/train/distributed.h"
#include "ragruss/vision/clip_vision.h"
#include "ragruss/vision/encoder.h"
#include "ragruss/vlm/answers.h"
#include "ragruss/vlm/steps.h"
#include "support/test_support.h"
#include "vlm/fixture.h"

namespace fs = std::filesystem;

namespace ragruss::bundle {
namespace {

using test::error_of;

constexpr std::int64_t kMaxNewTokens = 12;

// The run: MiniWorld's dataset and LLaMA, a random CLIP tower (64 px, patch 32: 4 patch tokens of
// width 12, as the features), a random retriever with its database over the training entries, and
// two fine-tuning steps with LoRA.
struct MiniRun {
  vlm::testing::MiniWorld w;
  fs::path features, encoder, retriever, model, merged, adapter;
  MiniRun();
  ExportRequest export_request(const fs::path& out, const std::string& llm) const {
    ExportRequest r;
    r.encoder_dir = encoder;
    r.features_file = features;
    r.retriever_dir = retriever;
    r.model_dir = model;
    r.dataset_dir = w.dataset;
    r.out_dir = out;
    r.options.llm = llm;
    return r;
  }
};

void write_clip_folder(const fs::path& dir, const vision::VisionConfig& c, std::uint64_t seed) {
  const auto enc = vision::VisionEncoder::random(c, seed);
  vision::write_hf_folder(dir, enc.model(), c);
}

MiniRun::MiniRun() {
  w.patches = 4;  // the encoder's grid: (64 / 32)^2
  features = w.other_features("encoder-a", w.feature_dim);
  encoder = w.tmp / "encoder";
  vision::VisionConfig vc;
  vc.hidden_size = w.feature_dim;
  vc.intermediate_size = 2 * w.feature_dim;
  vc.num_hidden_layers = 2;
  vc.num_attention_heads = 2;
  vc.image_size = 64;
  vc.patch_size = 32;
  write_clip_folder(encoder, vc, 5);

  // The retriever (untrained: the round trip needs the same model, not a good one) and its database,
  // one row per training entry as train-retriever writes it (id train_<c_train row>).
  retriever = w.tmp / "retriever";
  rag::ResMlpOptions ro;
  ro.input_dim = 2 * w.feature_dim + w.wf.embedding_dim();
  ro.hidden_dim = 16;
  ro.blocks = 1;
  ro.output_dim = 8;
  torch::manual_seed(9);
  rag::ResMlp net(ro);
  net->eval();
  rag::save_retriever(retriever, net);
  const auto f = features::FeatureFile::open(features);
  const at::Tensor cls = f.cls();
  const auto c_train = dataset::read_conversations(w.dataset / "c_train.jsonl");
  std::vector<rag::ContextItem> items;
  std::vector<std::int64_t> first, last, prev;
  for (std::size_t e = 0; e < c_train.size(); ++e) {
    const auto& s = c_train[e];
    rag::ContextItem it;
    it.id = "train_" + std::to_string(e);
    it.subject = s["subject"].get<std::string>();
    first.push_back(s["frames"][0].get<std::int64_t>());
    last.push_back(s["frames"][1].get<std::int64_t>());
    it.frame_first = std::to_string(first.back());
    it.frame_last = std::to_string(last.back());
    it.prev_stage = w.wf.find_stage(s["previous_stage"].get<std::string>());
    it.stage = w.wf.find_stage(s["stage"].get<std::string>());
    prev.push_back(it.prev_stage);
    items.push_back(std::move(it));
  }
  const at::Tensor inputs =
      rag::retriever_input(cls.index_select(0, torch::tensor(last)), cls.index_select(0, torch::tensor(first)),
                           torch::tensor(prev), rag::stage_embedding_table(w.wf));
  rag::DatabaseOptions save_only;
  save_only.projection = 0;
  rag::ContextDatabase(rag::embed_all(net, inputs, 64), items, save_only).save(retriever / "database");

  model = w.tmp / "finetune";
  vlm::FinetuneRequest ft;
  ft.dataset_dir = w.dataset;
  ft.features_file = features;
  ft.llm_dir = w.llm;
  ft.out_dir = model;
  ft.options.train.lr = 1e-2;
  ft.options.train.batch_size = 4;
  ft.options.train.micro_batch_size = 2;
  ft.options.train.max_steps = 2;
  ft.options.train.epochs = 1;
  ft.options.train.validation_samples = 4;
  ft.options.train.warmup_fraction = 0.0;
  ft.options.lora.r = 4;
  ft.options.lora.alpha = 8;
  static train::ProcessGroup group(train::DistributedEnv{});
  vlm::run_finetune(ft, group);

  merged = w.tmp / "bundle_merged";
  adapter = w.tmp / "bundle_adapter";
  run_export(export_request(merged, "merged"));
  run_export(export_request(adapter, "adapter"));
}

MiniRun& run() {
  static MiniRun r;
  return r;
}

struct Query {
  int previous_stage;
  int k;
  Mode mode;
};
const std::vector<Query> kQueries = {
    {0, 2, Mode::rag}, {2, 1, Mode::rag}, {3, 0, Mode::vlm_only}, {1, 2, Mode::rag_only}};

// (64, 64) uint8 frames: I_t and I_{t-D} of query q.
std::pair<at::Tensor, at::Tensor> images(int q) {
  torch::manual_seed(100 + q);
  const at::Tensor current = torch::randint(0, 256, {64, 64}, torch::kUInt8);
  const at::Tensor previous = torch::randint(0, 256, {64, 64}, torch::kUInt8);
  return {current, previous};
}

std::string replace_all(std::string text, const std::string& from, const std::string& to) {
  for (auto pos = text.find(from); pos != std::string::npos; pos = text.find(from, pos + to.size()))
    text.replace(pos, from.size(), to);
  return text;
}

// What the run's own models answer, each loaded from its own folder: encoder -> retriever ->
// database top-k -> the dataset-C prompt with those contexts -> generate_turns on the finetune output
// (adapter unmerged).
struct Direct {
  const MiniRun& r;
  vision::VisionEncoder encoder = vision::VisionEncoder::load(r.encoder);
  rag::ResMlp retriever = rag::load_retriever(r.retriever);
  rag::ContextDatabase db = rag::ContextDatabase::load(r.retriever / "database");
  features::FeatureFile features = features::FeatureFile::open(r.features);
  vlm::VlmModel model = vlm::load_vlm(r.model);
  std::vector<nlohmann::ordered_json> c_train = dataset::read_conversations(r.w.dataset / "c_train.jsonl");
  dataset::Recipe recipe = dataset::load_recipe(r.w.dataset / "recipe.yaml");

  struct Result {
    std::vector<std::string> ids;
    std::vector<float> similarities;
    std::vector<std::string> texts;
  };
  Result answer(const at::Tensor& current, const at::Tensor& previous, int previous_stage, int k, bool generate) {
    const auto& wf = r.w.wf;
    c10::InferenceMode guard;
    const auto enc = encoder.encode_images({previous, current}, -2);
    Result out;
    nlohmann::ordered_json contexts = nlohmann::ordered_json::array();
    if (k > 0) {
      const at::Tensor q = retriever->forward(rag::retriever_input(
          enc.cls.narrow(0, 1, 1), enc.cls.narrow(0, 0, 1), torch::tensor({static_cast<std::int64_t>(previous_stage)}),
          rag::stage_embedding_table(wf)));
      const auto top = db.search(q, k);
      for (int j = 0; j < k; ++j) {
        const auto& item = db.item(top.indices[0][j].item<std::int64_t>());
        out.ids.push_back(item.id);
        out.similarities.push_back(top.scores[0][j].item<float>());
        contexts.push_back(dataset::make_context(c_train.at(std::stoul(item.id.substr(6))), out.similarities.back()));
      }
    }
    if (!generate) return out;
    const auto& qs = recipe.dataset_c;
    const std::string prev = previous_stage > 0 ? wf.stage(previous_stage).name : qs.no_previous_stage;
    const std::string& ph = model.spec.prompt.image_placeholder;
    auto ask = [&](const std::string& question) { return replace_all(question, "{previous_stage}", prev); };
    nlohmann::ordered_json sample{{"id", "query"}, {"image", {"previous", "current"}}, {"frames", {-1, -2}}};
    sample["conversations"] = nlohmann::ordered_json::array(
        {{{"from", "human"}, {"value", ph + "\n" + ph + "\n" + ask(qs.stage_questions.front())}},
         {{"from", "gpt"}, {"value", ""}},
         {{"from", "human"}, {"value", ask(qs.explanation_questions.front())}},
         {{"from", "gpt"}, {"value", ""}},
         {{"from", "human"}, {"value", ask(qs.api_questions.front())}},
         {{"from", "gpt"}, {"value", ""}}});
    sample["contexts"] = contexts;
    const auto prompt =
        dataset::build_prompt(sample, k, dataset::task_description(wf, model.spec.prompt), model.spec.prompt);
    std::vector<at::Tensor> patches;
    for (auto id : prompt.frames)
      patches.push_back(id < 0 ? enc.patches[id == -1 ? 0 : 1] : features.patch_tokens({id})[0]);
    out.texts = vlm::generate_turns(model, prompt.conversations, torch::stack(patches), kMaxNewTokens).texts;
    return out;
  }
};

TEST(BundleRoundTrip, AnswersAsTheRunsOwnModels) {
  const MiniRun& r = run();
  Direct direct{r};
  const auto a = Assistant::load(r.merged);
  EXPECT_EQ(a.manifest()["llm"]["packaging"], "merged");
  EXPECT_EQ(a.image_rows(), 64);
  for (std::size_t q = 0; q < kQueries.size(); ++q) {
    const auto& query = kQueries[q];
    const auto [current, previous] = images(static_cast<int>(q));
    const Answer got = a.ask(current, previous, query.previous_stage, query.k, query.mode, kMaxNewTokens);
    const int k = query.mode == Mode::vlm_only ? 0 : query.k;
    const auto want = direct.answer(current, previous, query.previous_stage, k, query.mode != Mode::rag_only);
    ASSERT_EQ(got.contexts.size(), want.ids.size()) << "query " << q;
    for (std::size_t j = 0; j < want.ids.size(); ++j) {
      EXPECT_EQ(got.contexts[j]["id"], want.ids[j]) << "query " << q << " context " << j;
      EXPECT_EQ(got.contexts[j]["similarity"].get<double>(), static_cast<double>(want.similarities[j]))
          << "query " << q;
    }
    EXPECT_EQ(got.texts, want.texts) << "query " << q;
    if (query.mode == Mode::rag_only) {
      const auto& top = direct.c_train.at(std::stoul(want.ids[0].substr(6)));
      EXPECT_EQ(got.stage, r.w.wf.find_stage(top["stage"].get<std::string>()));
      EXPECT_EQ(got.api, r.w.wf.api_index(top["next_api"].get<std::string>()));
    } else {
      ASSERT_EQ(want.texts.size(), 3u);
      EXPECT_EQ(got.stage, vlm::parse_stage(want.texts[0], r.w.wf));
      EXPECT_EQ(got.api, vlm::parse_api(want.texts[2], r.w.wf));
    }
  }
}

TEST(BundleRoundTrip, FrameCacheGivesTheSameAnswersAndServesRepeatedContexts) {
  // The contexts' projected frames kept by frame id: the same bits as projecting them again, so the
  // same answers; a query asked again takes every context frame from the cache.
  const MiniRun& r = run();
  auto a = Assistant::load(r.merged);
  a.set_frame_cache(false);
  std::vector<Answer> plain;
  for (int q = 0; q < 3; ++q) {
    const auto [current, previous] = images(q);
    plain.push_back(a.ask(current, previous, q + 1, 2, Mode::rag, kMaxNewTokens));
    EXPECT_EQ(plain.back().cached_frames, 0);
  }
  a.set_frame_cache(true);
  for (int pass = 0; pass < 2; ++pass)
    for (int q = 0; q < 3; ++q) {
      const auto [current, previous] = images(q);
      const Answer got = a.ask(current, previous, q + 1, 2, Mode::rag, kMaxNewTokens);
      EXPECT_EQ(got.texts, plain[static_cast<std::size_t>(q)].texts) << "pass " << pass << " query " << q;
      EXPECT_EQ(got.contexts, plain[static_cast<std::size_t>(q)].contexts);
      if (pass == 1) EXPECT_EQ(got.cached_frames, 4) << "query " << q;  // 2 contexts x 2 frames
      EXPECT_EQ(got.work_json()["cached_frames"], got.cached_frames);
      EXPECT_TRUE(got.work_json()["timing_ms"].contains("project"));
    }
}

TEST(BundleRoundTrip, ConstrainedAnswersAreWorkflowNamesAfterThePreviousStage) {
  // A barely trained model answers free text; constrained, the stage is the previous stage or the
  // next one and the API a workflow API, never invalid.
  const MiniRun& r = run();
  const auto a = Assistant::load(r.merged);
  for (int previous = 0; previous <= r.w.wf.stage_count(); previous += 3) {
    const auto [current, prev_image] = images(previous);
    const Answer got = a.ask(current, prev_image, previous, 2, Mode::rag, kMaxNewTokens, vlm::Decoding::constrained);
    ASSERT_GT(got.stage, 0) << got.texts.at(0);
    if (previous > 0) {
      EXPECT_GE(got.stage, previous);
      EXPECT_LE(got.stage, previous + 1);
    }
    EXPECT_GE(got.api, 0) << got.texts.at(2);
    // Consistent: the same stage, and the explanation and API the workflow gives it.
    const Answer same = a.ask(current, prev_image, previous, 2, Mode::rag, kMaxNewTokens, vlm::Decoding::consistent);
    EXPECT_EQ(same.stage, got.stage);
    EXPECT_EQ(same.texts.at(1), r.w.wf.stage(same.stage).explanation);
    EXPECT_EQ(r.w.wf.apis()[static_cast<std::size_t>(same.api)].name, r.w.wf.stage(same.stage).next_api);
  }
}

TEST(BundleModes, OneDecodingSuffixThenConfirm) {
  for (const char* m :
       {"rag@2", "rag@2+constrained", "rag@2+consistent", "rag@2+consistent+confirm", "vlm-only+consistent",
        "rag-only@8+confirm", "rag@2+confirm3", "rag-only@8+confirm8", "rag@2+confirm-motion",
        "rag@2+consistent+confirm3-motion", "rag@2+retract", "rag@2+consistent+retract+confirm-motion",
        "rag@2+consistent-back", "vlm-only+consistent-back", "rag@2+consistent-back+confirm-motion",
        "rag-only@8+retract+confirm", "rag@2+retract3", "rag@2+consistent+retract8+confirm3-motion"})
    EXPECT_TRUE(is_bundle_mode(m)) << m;
  // A serve request asks for it with "consistent": true.
  const auto wf = workflow::Workflow::load_default();
  const auto decoding = [&](const char* line, ServeDefaults defaults) {
    return parse_serve_request(line, wf, defaults).decoding;
  };
  EXPECT_EQ(decoding(R"({"current": "a.png", "previous": "b.png", "consistent": true})", {}),
            vlm::Decoding::consistent);
  EXPECT_EQ(decoding(R"({"current": "a.png", "previous": "b.png", "constrained": true})", {}),
            vlm::Decoding::constrained);
  EXPECT_EQ(decoding(R"({"current": "a.png", "previous": "b.png"})", {}), vlm::Decoding::free);
  // A key left out takes the default's: "consistent": false under a consistent default leaves it
  // constrained; "constrained": false leaves a consistent default consistent.
  ServeDefaults consistent_default;
  consistent_default.decoding = vlm::Decoding::consistent;
  EXPECT_EQ(decoding(R"({"current": "a.png", "previous": "b.png", "consistent": false})", consistent_default),
            vlm::Decoding::constrained);
  EXPECT_EQ(decoding(R"({"current": "a.png", "previous": "b.png", "constrained": false})", consistent_default),
            vlm::Decoding::consistent);
  EXPECT_NE(error_of([&] {
              parse_serve_request(R"({"current": "a.png", "previous": "b.png", "consistent": 1})", wf, {});
            }).find("consistent: expected true or false"),
            std::string::npos);
  // rag-only answers no text to decode; one decoding at most; +retract after it; +confirm goes last.
  for (const char* m : {"rag-only+consistent",
                        "rag-only@8+consistent-back",
                        "rag@2+consistent+consistent-back",
                        "rag@2+consistent-back+consistent",
                        "rag@2+consistent-backward",
                        "rag@2+constrained+consistent",
                        "rag@2+consistent+constrained",
                        "rag@2+confirm+consistent",
                        "rag@0+consistent",
                        "rag@2+confirm1",
                        "rag@2+confirm9",
                        "rag@2+confirm33",
                        "rag@2+confirmx",
                        "rag@2+confirm3+confirm",
                        "rag@2+confirm-motion3",
                        "rag@2+confirm1-motion",
                        "rag@2+confirm-motio",
                        "rag@2+confirm-motion-motion",
                        "rag@2+retract+consistent",
                        "rag@2+confirm+retract",
                        "rag@2+retract+retract",
                        "rag@2+retract0",
                        "rag@2+retract9",
                        "rag@2+retract12",
                        "rag@2+retract-motion"})
    EXPECT_FALSE(is_bundle_mode(m)) << m;
}

// `ask --serve --policy` request lines: a frame per step; the keys of a single query are refused.
TEST(BundleExamination, ExaminationRequestsTakeAFrameAndNoQueryKeys) {
  const auto r = parse_examination_request(R"({"id": 3, "examination": "left", "current": "a.png", "reset": true})");
  EXPECT_EQ(r.examination, "\"left\"");
  EXPECT_TRUE(r.reset);
  EXPECT_FALSE(r.end);
  EXPECT_EQ(r.current.path, "a.png");
  EXPECT_EQ(parse_examination_request(R"({"current": {"path": "a.png"}})").examination, "");
  EXPECT_EQ(parse_examination_request(R"({"examination": 7, "end": true})").examination, "7");
  nlohmann::json id;
  for (const auto& [line, error] : std::vector<std::pair<std::string, std::string>>{
           {R"({"id": 1, "current": "a.png", "previous": "b.png"})", "previous: not taken with --policy"},
           {R"({"current": "a.png", "previous_stage": "Examine CCA proximal"})", "previous_stage: not taken"},
           {R"({"current": "a.png", "k": 2})", "k: not taken"},
           {R"({"current": "a.png", "consistent": true})", "consistent: not taken"},
           {R"({"current": "a.png", "examination": 1.5})", "examination: expected a string or an integer"},
           {R"({"current": "a.png", "reset": 1})", "reset: expected true or false"},
           {R"({"examination": "a", "end": true, "current": "a.png"})", "end: ends the examination"},
           {R"({"examination": "a"})", "needs a \"current\" image"},
           {R"([1])", "expected a JSON object"},
       })
    EXPECT_NE(error_of([&] { parse_examination_request(line, &id); }).find(error), std::string::npos) << line;
  EXPECT_EQ(id, 1);  // the id of the first refused line, for its error reply
}

// `ask --serve --policy`: an Examination fed the frames a closed loop rendered decides every step as
// that loop's policy of the same mode did (frame pairing, fed-back stage and motion), and a new one
// starts over. (The mini run's untrained model answers one stage throughout; vlm_e2e_test replays a
// trained model's examination, whose stages change, through `ask --serve --policy`.)
TEST(BundleExamination, StepsAsTheClosedLoopPolicyOfItsMode) {
  const MiniRun& r = run();
  const auto a = std::make_shared<const Assistant>(Assistant::load(r.merged));
  const volume::Subject& subject = eval::test::subject(0);
  eval::EvaluateOptions o;
  o.probe.rows = a->image_rows();
  o.probe.columns = a->image_cols();
  o.loop.window_frames = a->window_frames();
  o.loop.max_steps = 12;
  eval::PolicyContext context;
  context.workflow = &a->workflow();
  for (const char* mode :
       {"rag@2+retract+confirm-motion", "rag-only@3+confirm", "rag@1+retract", "rag-only@3+retract2"}) {
    const eval::LoopResult loop =
        eval::run_closed_loop(subject, a->workflow(), o, bundle_policy_factory(a, kMaxNewTokens)(mode, context));
    ASSERT_EQ(loop.steps.size(), 12u) << mode << ": " << loop.outcome;  // the mini model never stops
    Examination exam(a, mode, kMaxNewTokens);
    const auto frame = [&](std::size_t t) {
      return torch::from_blob(const_cast<std::uint8_t*>(loop.frames[t].data()), {o.probe.rows, o.probe.columns},
                              torch::kUInt8)
          .clone();
    };
    for (std::size_t t = 0; t < loop.steps.size(); ++t) {
      const eval::Decision d = exam.step(frame(t));
      const eval::Decision& want = loop.steps[t].decision;
      EXPECT_EQ(d.stage, want.stage) << mode << " step " << t;
      EXPECT_EQ(d.api, want.api) << mode << " step " << t;
      EXPECT_EQ(d.text, want.text) << mode << " step " << t;
      EXPECT_EQ(d.extra.value("contexts", nlohmann::json()), want.extra.value("contexts", nlohmann::json()))
          << mode << " step " << t;
      const nlohmann::json j = exam.reply(d);
      EXPECT_EQ(j["step"], static_cast<int>(t));
      EXPECT_EQ(j["stage_number"], d.stage);
      if (d.stage > 0) EXPECT_EQ(j["stage"], a->workflow().stage(d.stage).name);
    }
    EXPECT_EQ(exam.steps(), static_cast<int>(loop.steps.size()));
    // A new examination over the same first frame answers the loop's first step again.
    Examination fresh(a, mode, kMaxNewTokens);
    EXPECT_EQ(fresh.step(frame(0)).text, loop.steps[0].decision.text) << mode;
  }
  EXPECT_NE(error_of([&] { Examination(a, "rag@2+nope", kMaxNewTokens); }).find("rag@2+nope"), std::string::npos);
  Examination exam(a, "rag@1", kMaxNewTokens);
  EXPECT_NE(error_of([&] {
              exam.step(torch::zeros({32, 64}, torch::kUInt8));
            }).find("expected a 64 x 64"),
            std::string::npos);
  EXPECT_EQ(exam.steps(), 0);  // a refused frame is not a step
}

TEST(BundleRoundTrip, AdapterBundleReferencesTheBaseAndAnswersAsTheMergedOne) {
  const MiniRun& r = run();
  EXPECT_FALSE(fs::exists(r.adapter / "llm"));
  EXPECT_TRUE(fs::exists(r.adapter / "vlm" / "adapter" / "adapter_config.json"));
  EXPECT_TRUE(fs::exists(r.adapter / "vlm" / "adapter" / "adapter_model.safetensors"));
  const auto m = verify_bundle(r.adapter);
  EXPECT_EQ(m["llm"]["packaging"], "adapter");
  EXPECT_EQ(m["llm"]["base"]["path"], fs::canonical(r.w.llm).string());
  for (const char* f : {"config.json", "model.safetensors", "tokenizer.model"}) {
    ASSERT_TRUE(m["llm"]["base"]["files"].contains(f)) << f;
    EXPECT_EQ(m["llm"]["base"]["files"][f]["sha256"], sha256_file(r.w.llm / f)) << f;
  }
  const auto merged = Assistant::load(r.merged);
  const auto adapter = Assistant::load(r.adapter);
  for (std::size_t q = 0; q < kQueries.size(); ++q) {
    const auto& query = kQueries[q];
    const auto [current, previous] = images(static_cast<int>(q));
    const Answer a = merged.ask(current, previous, query.previous_stage, query.k, query.mode, kMaxNewTokens);
    const Answer b = adapter.ask(current, previous, query.previous_stage, query.k, query.mode, kMaxNewTokens);
    EXPECT_EQ(a.texts, b.texts) << "query " << q;
    EXPECT_EQ(a.contexts, b.contexts) << "query " << q;
    EXPECT_EQ(a.stage, b.stage);
    EXPECT_EQ(a.api, b.api);
  }
  // The base changed or gone: one error naming the base's file.
  const fs::path weights = r.w.llm / "model.safetensors";
  const std::string original = read_text_file(weights);
  std::string changed = original;
  changed[changed.size() / 2] ^= 0x01;
  test::write_text(weights, changed);
  const std::string e = error_of([&] { Assistant::load(r.adapter); });
  test::write_text(weights, original);
  EXPECT_NE(e.find("base LLM " + fs::canonical(weights).string() + ": SHA-256 differs"), std::string::npos) << e;
  fs::rename(r.w.llm / "tokenizer.model", r.w.tmp / "tokenizer.model.away");
  const std::string gone = error_of([&] { verify_bundle(r.adapter); });
  fs::rename(r.w.tmp / "tokenizer.model.away", r.w.llm / "tokenizer.model");
  EXPECT_NE(gone.find("base LLM " + (fs::canonical(r.w.llm) / "tokenizer.model").string() + ": missing"),
            std::string::npos)
      << gone;
  EXPECT_NO_THROW(verify_bundle(r.adapter));
  // A model folder without an adapter (pretrain-projector's) cannot be exported as one.
  auto no_adapter = r.export_request(r.w.tmp / "bundle_none", "adapter");
  no_adapter.model_dir = r.w.tmp / "no_adapter";
  fs::create_directories(no_adapter.model_dir);
  fs::copy_file(r.model / vlm::kProjectorFile, no_adapter.model_dir / vlm::kProjectorFile);
  test::write_text(no_adapter.model_dir / vlm::kVlmSpecFile,
                   replace_all(read_text_file(r.model / vlm::kVlmSpecFile), "adapter: adapter", "adapter: \"\""));
  EXPECT_NE(error_of([&] { run_export(no_adapter); }).find("holds no adapter"), std::string::npos);
}

// Each file of the bundle (bundle.json included) with one byte changed, removed, and a file added:
// verify_bundle and Assistant::load refuse it with one error that names the file.
void expect_tamper_refused(const fs::path& dir) {
  const auto manifest = verify_bundle(dir);
  std::vector<std::string> files{kManifestFile};
  for (const auto& [rel, meta] : manifest["files"].items()) files.push_back(rel);
  const std::string prefix = "bundle " + dir.string() + ": ";
  for (const auto& rel : files) {
    const fs::path p = dir / rel;
    const std::string original = read_text_file(p);
    std::string changed = original;
    changed[changed.size() / 2] ^= 0x01;
    test::write_text(p, changed);
    const std::string e = error_of([&] { verify_bundle(dir); });
    EXPECT_EQ(e.rfind(prefix + rel + ": ", 0), 0u) << rel << " changed: " << e;
    EXPECT_EQ(e, error_of([&] { Assistant::load(dir); })) << rel;
    test::write_text(p, original);
    fs::rename(p, dir.parent_path() / "away");
    const std::string removed = error_of([&] { verify_bundle(dir); });
    fs::rename(dir.parent_path() / "away", p);
    EXPECT_EQ(removed.rfind(prefix + rel + ": ", 0), 0u) << rel << " removed: " << removed;
    EXPECT_TRUE(removed.find("missing") != std::string::npos || removed.find("no such file") != std::string::npos)
        << removed;
  }
  for (const std::string rel : {"extra.txt", "vlm/extra.bin"}) {
    test::write_text(dir / rel, "x");
    const std::string e = error_of([&] { Assistant::load(dir); });
    fs::remove(dir / rel);
    EXPECT_EQ(e, prefix + rel + ": not listed in bundle.json (added after export)");
  }
  EXPECT_NO_THROW(verify_bundle(dir));
}

TEST(BundleVerify, EveryChangedRemovedOrAddedFileIsRefused) {
  expect_tamper_refused(run().merged);
  expect_tamper_refused(run().adapter);
}

TEST(BundleVerify, AnotherFormatVersionIsRefused) {
  const MiniRun& r = run();
  test::TempDir tmp;
  const fs::path dir = tmp / "b";
  fs::copy(r.merged, dir, fs::copy_options::recursive);
  auto j = nlohmann::json::parse(read_text_file(dir / kManifestFile));
  j["format_version"] = kBundleFormatVersion + 1;
  test::write_text(dir / kManifestFile, j.dump(2) + "\n");
  EXPECT_NE(error_of([&] {
              verify_bundle(dir);
            }).find("bundle.json: format_version 3, this ragruss reads version 2 (export the bundle again"),
            std::string::npos);
}

TEST(BundleVerify, ForgedManifestsAreOneClearError) {
  // bundle.json edited and its own hash recomputed (so the self-check passes): names outside the
  // bundle and values of the wrong type are refused as errors, never followed or thrown as internal.
  const MiniRun& r = run();
  test::TempDir tmp;
  const auto forged = [&](const std::string& name, const std::function<void(nlohmann::json&)>& edit) {
    const fs::path dir = tmp / name;
    fs::copy(r.merged, dir, fs::copy_options::recursive);
    auto j = nlohmann::json::parse(read_text_file(dir / kManifestFile));
    edit(j);
    j.erase("bundle_sha256");
    j["bundle_sha256"] = sha256_hex(j.dump(2) + "\n");
    test::write_text(dir / kManifestFile, j.dump(2) + "\n");
    return error_of([&] { verify_bundle(dir); });
  };
  test::write_text(tmp / "outside.txt", "x");
  EXPECT_NE(forged("escape",
                   [](nlohmann::json& j) {
                     j["files"]["../outside.txt"] = {{"size", 1}, {"sha256", "0"}};
                   })
                .find("bundle.json: files: \"../outside.txt\" is not a file inside the bundle"),
            std::string::npos);
  EXPECT_NE(forged("absolute",
                   [&](nlohmann::json& j) {
                     j["files"][(tmp / "outside.txt").string()] = {{"size", 1}, {"sha256", "0"}};
                   })
                .find("is not a file inside the bundle"),
            std::string::npos);
  EXPECT_NE(forged("size", [](nlohmann::json& j) { j["files"]["workflow.yaml"]["size"] = "big"; })
                .find("files.workflow.yaml: expected {size: integer, sha256: string}"),
            std::string::npos);
  EXPECT_NE(forged("format", [](nlohmann::json& j) { j["format"] = 7; }).find("bundle.json: format: expected"),
            std::string::npos);
  EXPECT_NE(forged("version", [](nlohmann::json& j) { j["format_version"] = "2"; })
                .find("format_version: expected an integer"),
            std::string::npos);
}

TEST(BundleExport, WritesNoRunFilesBesideBundleJson) {
  // bundle.json is the step's manifest (experiments' `manifest: bundle/bundle.json`): no
  // manifest.json, config.yaml or log.txt in the bundle, and nothing left beside it.
  const MiniRun& r = run();
  for (const char* f : {"manifest.json", "config.yaml", "log.txt"}) EXPECT_FALSE(fs::exists(r.merged / f)) << f;
  EXPECT_FALSE(fs::exists(r.w.tmp / "bundle_merged.partial"));
  const auto m = verify_bundle(r.merged);
  EXPECT_EQ(m["configs"]["export"]["llm"], "merged");
  EXPECT_EQ(m["sources"]["model"], fs::absolute(r.model).string());
  EXPECT_EQ(m["contexts"].get<std::int64_t>(),
            static_cast<std::int64_t>(dataset::read_conversations(r.w.dataset / "c_train.jsonl").size()));
  EXPECT_NE(error_of([&] {
              run_export(r.export_request(r.w.tmp / "b_bad", "split"));
            }).find("llm \"split\": expected merged or adapter"),
            std::string::npos);
}

// The parts open in the Python tools our users have: tests/bundle/read_bundle.py checks the LLM as a
// Hugging Face LLaMA folder, the projector under LLaVA's names, the adapter in the PEFT layout, the
// database in HDF5 and bundle.json's hashes with hashlib, and prints what it found.
TEST(BundleInterop, PartsOpenInPythonTools) {
  for (const char* module : {"torch", "numpy", "h5py"})
    if (!test::python_has(module)) GTEST_SKIP() << "/usr/bin/python3 lacks " << module;
  const MiniRun& r = run();
  const fs::path script = test::source_dir() / "tests" / "bundle" / "read_bundle.py";
  for (const fs::path& dir : {r.merged, r.adapter}) {
    const auto out = test::run_shell("/usr/bin/python3 '" + script.string() + "' '" + dir.string() + "'");
    ASSERT_EQ(out.exit_code, 0) << out.output;
    const auto j = nlohmann::json::parse(out.output.substr(out.output.rfind("\n{") + 1));
    const auto m = verify_bundle(dir);
    EXPECT_EQ(j["files_hashed"].get<std::size_t>(), m["files"].size());
    EXPECT_EQ(j["contexts"], m["contexts"]);
    EXPECT_EQ(j["projector"], nlohmann::json({"model.mm_projector.0.bias", "model.mm_projector.0.weight",
                                              "model.mm_projector.2.bias", "model.mm_projector.2.weight"}));
    EXPECT_EQ(j["context_patches"], nlohmann::json({j["context_frames"], 4, r.w.feature_dim}));
    if (dir == r.merged) {
      EXPECT_EQ(j["llm_tensors"].get<int>(), 2 * 9 + 3);  // 9 per layer, embeddings, norm, lm_head
      EXPECT_FALSE(j.contains("adapter_tensors"));
    } else {
      EXPECT_EQ(j["llm_tensors"].get<int>(), 2 * 9 + 3);  // the base, read at its path
      EXPECT_EQ(j["adapter_tensors"].get<int>(), 2 * 7 * 2);
    }
  }
}

}  // namespace
}  // namespace ragruss::bundle
