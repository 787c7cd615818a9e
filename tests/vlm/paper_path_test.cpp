// The paper-scale path (configs/models/paper.yaml: PubMedCLIP ViT-B/32, a 768 -> 4096 projector,
// Vicuna v1.5 7B with LoRA) run through the same library calls on the tiny Hugging Face fixtures
// (../shared/fixtures/hf_tiny): the LLaMA from its sharded .bin files (with rotary inv_freq buffers)
// and from its safetensors shards, the real LLaMA-2 tokenizer, features from the CLIP vision tower
// through run_features, then run_pretrain_projector, run_finetune (the paper's LoRA) and answers
// from the saved model folder. Skipped when ../shared is absent.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fstream>
#include <iostream>
#include <memory>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/resources.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/features/features.h"
#include "ragruss/h5/h5.h"
#include "ragruss/llm/conversation.h"
#include "ragruss/llm/lora.h"
#include "ragruss/train/distributed.h"
#include "ragruss/vision/vision_config.h"
#include "ragruss/vlm/answers.h"
#include "ragruss/vlm/steps.h"
#include "support/test_support.h"
#include "vlm/fixture.h"

namespace fs = std::filesystem;

namespace ragruss::vlm {
namespace {

using test::error_of;

constexpr const char* kLlamaFixture = "fixtures/hf_tiny/llama";
constexpr const char* kClipFixture = "fixtures/hf_tiny/clip_vision";
constexpr const char* kLlama2Tokenizer = "reference/llama2/tokenizer.model";

// configs/models/paper.yaml, one library struct per section.
struct PaperModels {
  vision::VisionConfig vision;
  llm::LlamaConfig language;
  llm::LlamaLoadOptions llm;
  ProjectorOptions projector;
  llm::LoraOptions lora;
};

PaperModels paper_models() {
  const fs::path file = find_resource("configs/models/paper.yaml");
  // A fresh document per section: config::section's `out.root = child` assigns through yaml-cpp's
  // reference semantics and so replaces the source document's root by the section.
  auto read = [&](const char* key, auto& into) { config::read(config::section(config::load_file(file), key), into); };
  PaperModels p;
  read("vision", p.vision);
  read("language", p.language);
  read("llm", p.llm);
  read("projector", p.projector);
  read("lora", p.lora);
  return p;
}

train::ProcessGroup& single_process() {
  static train::ProcessGroup group(train::DistributedEnv{});
  return group;
}

// An LLM folder as lib/vlm takes it: the fixture's config.json and the named weight files (so the
// loader must use them) beside a tokenizer.model.
fs::path llm_folder(const fs::path& fixture, const fs::path& dest, const std::vector<std::string>& weights,
                    const fs::path& tokenizer) {
  fs::create_directories(dest);
  fs::copy_file(fixture / "config.json", dest / "config.json");
  for (const auto& w : weights) fs::copy_file(fixture / w, dest / w);
  fs::copy_file(tokenizer, dest / kTokenizerFile);
  return dest;
}

const std::vector<std::string> kBinShards = {"pytorch_model.bin.index.json", "pytorch_model-00001-of-00002.bin",
                                             "pytorch_model-00002-of-00002.bin"};
const std::vector<std::string> kSafetensorsShards = {"model.safetensors.index.json", "model-00001-of-00002.safetensors",
                                                     "model-00002-of-00002.safetensors"};

// The fixture's config.json with a longer max_position_embeddings: its 256 is below a dataset-C
// prompt with two contexts (6 x 49 visual tokens alone) and below the dataset-B samples here. Rotary positions have no
// weights, so the checkpoint is unchanged (Vicuna v1.5 has 4096).
void lengthen_positions(const fs::path& folder, int positions) {
  std::ifstream in(folder / "config.json");
  auto j = nlohmann::json::parse(in);
  in.close();
  j["max_position_embeddings"] = positions;
  fs::permissions(folder / "config.json", fs::perms::owner_write, fs::perm_options::add);
  test::write_text(folder / "config.json", j.dump(2));
}

// A frame store (frames.h5) for the MiniWorld's frame ids: seeded noise images, so run_features
// (what `ragruss features --encoder PUBMEDCLIP` calls) encodes them with the CLIP fixture.
void write_frame_store(const fs::path& dataset_dir, std::int64_t frames) {
  const std::uint64_t side = 64;
  torch::manual_seed(5);
  const at::Tensor images = torch::randint(0, 256, {frames, 64, 64}, torch::kLong).to(torch::kUInt8).contiguous();
  auto f = h5::File::create(dataset_dir / "frames.h5");
  f.set_attribute("/", "format", dataset::kFrameStoreFormat);
  f.set_attribute("/", "format_version", static_cast<std::int64_t>(dataset::kFrameStoreFormatVersion));
  f.create_dataset("images", h5::DType::u8, {static_cast<std::uint64_t>(frames), side, side})
      .write_rows(0, static_cast<std::uint64_t>(frames), images.data_ptr());
  f.close();
}

TrainOptions two_steps(TrainOptions t) {
  t.max_steps = 2;
  t.batch_size = 2;
  t.micro_batch_size = 1;
  t.max_samples = 4;
  t.validation_samples = 2;
  t.checkpoint_every_steps = 1;
  t.lr = 1e-3;
  return t;
}

TEST(PaperConfig, ModelsAgreeWithEachOtherAndTheTrainConfigs) {
  const PaperModels p = paper_models();
  EXPECT_EQ(p.projector.input_dim, p.vision.hidden_size);
  EXPECT_EQ(p.projector.output_dim, p.language.hidden_size);
  EXPECT_EQ(p.vision.hidden_size, 768);
  EXPECT_EQ(p.vision.num_patches(), 49);
  EXPECT_EQ(p.language.hidden_size, 4096);
  EXPECT_EQ(p.language.vocab_size, 32000);
  EXPECT_EQ(p.llm.device, "cuda");
  EXPECT_EQ(p.llm.precision, "bf16");
  EXPECT_EQ(p.projector.type, "paper");
  // The paper's LoRA is finetune.yaml's.
  const auto ft = config::load<FinetuneOptions>(find_resource("configs/train/finetune.yaml"));
  EXPECT_EQ(p.lora.r, ft.lora.r);
  EXPECT_EQ(p.lora.alpha, ft.lora.alpha);
  EXPECT_EQ(p.lora.dropout, ft.lora.dropout);
  EXPECT_EQ(p.lora.target_modules, ft.lora.target_modules);
  // 7B: 32 x (4 x 4096^2 + 3 x 4096 x 11008 + 2 x 4096) + 2 x 32000 x 4096 + 4096 = 6.74e9.
  const auto& c = p.language;
  const double params =
      static_cast<double>(c.num_hidden_layers) *
          (4.0 * c.hidden_size * c.hidden_size + 3.0 * c.hidden_size * c.intermediate_size + 2.0 * c.hidden_size) +
      2.0 * c.vocab_size * c.hidden_size + c.hidden_size;
  EXPECT_NEAR(params, 6.738e9, 1e7);
}

TEST(PaperPath, Llama2TokenizerIsRefusedByTheFixtureVocabularyButCoversTheWorkflow) {
  RAGRUSS_REQUIRE_SHARED(fixture, kLlamaFixture);
  RAGRUSS_REQUIRE_SHARED(tokenizer, kLlama2Tokenizer);
  test::TempDir tmp;
  const fs::path dir = llm_folder(fixture, tmp / "llm_bin", kBinShards, tokenizer);
  VlmModel m;
  const std::string e = error_of([&] { load_llm_folder(dir, {}, m); });
  EXPECT_NE(e.find("32000 pieces"), std::string::npos) << e;
  EXPECT_NE(e.find("1000 tokens"), std::string::npos) << e;
  // The LLaMA-2 vocabulary reproduces every answer string of the workflow (what pretrain-projector
  // and finetune check before training on Vicuna).
  const auto tok = llm::Tokenizer::load(tokenizer);
  const auto wf = workflow::Workflow::load_default();
  std::vector<std::string> strings;
  for (int s = 1; s <= wf.stage_count(); ++s) {
    strings.push_back(wf.stage(s).name);
    strings.push_back(wf.stage(s).explanation);
  }
  for (const auto& a : wf.apis()) strings.push_back(a.name);
  EXPECT_NO_THROW(check_tokenizer_covers(tok, strings, tokenizer.string()));
  // Text positions per sample under LLaMA-2 (bench/vlm/paper_estimate.py's inputs): dataset-C
  // prompts with two contexts and dataset-B samples, placeholders excluded.
  const testing::MiniWorld w;
  const dataset::PromptOptions po;
  const std::string task = dataset::task_description(w.wf, po);
  auto text_tokens = [&](const nlohmann::ordered_json& conversations) {
    const auto conv = llm::tokenize_conversation(tok, to_messages(conversations), llm::ConversationTemplate{});
    return static_cast<double>(conv.input_ids.size() - conv.image_positions.size());
  };
  double c_sum = 0, b_sum = 0;
  const auto c = dataset::read_conversations(w.dataset / "c_test.jsonl");
  for (const auto& s : c) c_sum += text_tokens(dataset::build_prompt(s, 2, task, po).conversations);
  const auto b = dataset::read_conversations(w.dataset / "b_train.jsonl");
  for (const auto& s : b) b_sum += text_tokens(s.at("conversations"));
  const double c_mean = c_sum / static_cast<double>(c.size()), b_mean = b_sum / static_cast<double>(b.size());
  std::cout << "LLaMA-2 text tokens per sample: dataset C (k = 2) " << c_mean << " over " << c.size()
            << " samples, dataset B " << b_mean << " over " << b.size() << " samples\n";
  RecordProperty("llama2_text_tokens_c_k2", std::to_string(c_mean));
  RecordProperty("llama2_text_tokens_b", std::to_string(b_mean));
  EXPECT_GT(c_mean, b_mean);
}

TEST(PaperPath, BinAndSafetensorsShardsLoadTheSameWeights) {
  RAGRUSS_REQUIRE_SHARED(fixture, kLlamaFixture);
  test::TempDir tmp;
  const fs::path tok = tmp / "tokenizer.model";
  const testing::MiniWorld w;
  fs::copy_file(w.llm / kTokenizerFile, tok);
  VlmModel bin, st;
  load_llm_folder(llm_folder(fixture, tmp / "bin", kBinShards, tok), {}, bin);
  load_llm_folder(llm_folder(fixture, tmp / "st", kSafetensorsShards, tok), {}, st);
  const auto a = bin.llm->named_parameters(), b = st.llm->named_parameters();
  ASSERT_EQ(a.size(), b.size());
  for (const auto& p : a) EXPECT_TRUE(torch::equal(p.value(), b[p.key()])) << p.key();
  // No inv_freq buffer became a parameter.
  for (const auto& p : a) EXPECT_EQ(p.key().find("inv_freq"), std::string::npos) << p.key();
}

// The whole chain on the fixtures, run once for the tests below: CLIP features -> pretrain-projector
// (LLM from .bin shards) -> finetune (LLM from safetensors shards, the paper's LoRA).
struct Chain {
  PaperModels paper = paper_models();
  testing::MiniWorld w;
  test::TempDir tmp;
  llm::LlamaLoadOptions load;
  fs::path features, llm_bin, llm_st;
  PretrainProjectorRequest projector, narrow;
  FinetuneRequest finetune;
  TrainSummary projector_summary, narrow_summary, finetune_summary;
  std::string refusal;  // finetune against the fixture's 256 positions
};

void run_chain(Chain& c, const fs::path& llama, const fs::path& clip) {
  const auto& w = c.w;
  // Features from the CLIP vision tower (hidden_states[-2]), as `ragruss features` writes them.
  write_frame_store(w.dataset, w.frames);
  features::FeaturesRequest fr;
  fr.dataset_dir = w.dataset;
  fr.encoder = clip.string();
  fr.out_file = c.features = c.tmp / "features.h5";
  RAGRUSS_CHECK(features::run_features(fr).complete, "features incomplete");

  // The LLM folders: fixture weights + the MiniWorld's trained vocabulary (the fixture embeds 1000
  // tokens, fewer than LLaMA-2's 32000: that refusal is tested above).
  const fs::path tok = c.tmp / "tokenizer.model";
  fs::copy_file(w.llm / kTokenizerFile, tok);
  c.llm_bin = llm_folder(llama, c.tmp / "llm_bin", kBinShards, tok);
  c.llm_st = llm_folder(llama, c.tmp / "llm_st", kSafetensorsShards, tok);
  // Even a dataset-B sample (1 x 49 visual + the text under this 400-piece vocabulary) is longer
  // than the fixture's 256 positions.
  lengthen_positions(c.llm_bin, 2048);

  // The paper's steps with the paper's options; only the device (no GPU here) and the schedule's
  // length differ. bf16 runs as on a GPU (emulated on CPUs without fast bf16 kernels).
  c.load = c.paper.llm;
  c.load.device = "cpu";
  auto& pr = c.projector;
  pr.dataset_dir = w.dataset;
  pr.features_file = c.features;
  pr.llm_dir = c.llm_bin;
  pr.out_dir = c.tmp / "projector";
  pr.options = config::load<ProjectorTrainOptions>(find_resource("configs/train/projector.yaml"));
  pr.options.llm = c.load;
  pr.options.projector.type = c.paper.projector.type;
  pr.options.train = two_steps(pr.options.train);
  c.projector_summary = run_pretrain_projector(pr, single_process());

  // The fixtures' CLIP and LLaMA are both 64 wide: against a 32-wide LLaMA (the MiniWorld's, an
  // exported Hugging Face folder) the projector's input stays the CLIP width and its output follows.
  c.narrow = pr;
  c.narrow.llm_dir = w.llm;
  c.narrow.out_dir = c.tmp / "projector_narrow";
  c.narrow.options.train.max_steps = 1;
  c.narrow_summary = run_pretrain_projector(c.narrow, single_process());

  // Fine-tuning on dataset C with two contexts per sample (icl's train_k_mix [2]): 6 x 49 visual
  // positions each. The fixture's max_position_embeddings (256) refuses them, naming the limit.
  std::string c_train;
  for (auto s : dataset::read_conversations(w.dataset / "c_train.jsonl")) {
    RAGRUSS_CHECK(s["contexts"].size() == 2, "a MiniWorld sample without two contexts");
    s["k"] = 2;
    c_train += s.dump() + "\n";
  }
  test::write_text(w.dataset / "c_train.jsonl", c_train);
  auto& ft = c.finetune;
  ft.dataset_dir = w.dataset;
  ft.features_file = c.features;
  ft.init_dir = pr.out_dir;
  ft.llm_dir = c.llm_st;
  ft.out_dir = c.tmp / "finetune_refused";
  ft.options = config::load<FinetuneOptions>(find_resource("configs/train/finetune.yaml"));
  ft.options.llm = c.load;
  ft.options.lora = c.paper.lora;
  ft.options.train = two_steps(ft.options.train);
  c.refusal = error_of([&] { run_finetune(ft, single_process()); });
  lengthen_positions(c.llm_st, 2048);
  ft.out_dir = c.tmp / "finetune";
  c.finetune_summary = run_finetune(ft, single_process());
}

const Chain& chain(const fs::path& llama, const fs::path& clip) {
  static std::unique_ptr<Chain> c;
  if (!c) {
    auto made = std::make_unique<Chain>();
    run_chain(*made, llama, clip);
    c = std::move(made);
  }
  return *c;
}

TEST(PaperPath, FeaturesProjectorAndFinetuneOnTheFixtures) {
  RAGRUSS_REQUIRE_SHARED(llama, kLlamaFixture);
  RAGRUSS_REQUIRE_SHARED(clip, kClipFixture);
  const Chain& c = chain(llama, clip);
  const auto feats = features::FeatureFile::open(c.features);
  EXPECT_EQ(feats.dim(), 64);
  EXPECT_EQ(feats.patches(), 49);
  EXPECT_EQ(feats.frames(), c.w.frames);

  ASSERT_TRUE(c.projector_summary.train.complete);
  EXPECT_EQ(c.projector_summary.train.steps, 2);
  EXPECT_TRUE(std::isfinite(c.projector_summary.train.final_train_loss));
  const auto spec = config::load<VlmSpec>(c.projector.out_dir / kVlmSpecFile);
  EXPECT_EQ(spec.projector.input_dim, feats.dim());  // the CLIP width
  EXPECT_EQ(spec.projector.output_dim, 64);          // the LLaMA width (config.json hidden_size)
  EXPECT_EQ(spec.patches, 49);
  EXPECT_EQ(spec.encoder_id, feats.encoder_id());
  const auto st = checkpoint::read_safetensors(c.projector.out_dir / kProjectorFile).tensors;
  ASSERT_EQ(st.size(), 4u);
  EXPECT_EQ(st.at("0.weight").sizes(), (std::vector<std::int64_t>{64, 64}));
  EXPECT_EQ(st.at("2.weight").sizes(), (std::vector<std::int64_t>{64, 64}));
  ASSERT_TRUE(c.narrow_summary.train.complete);
  const auto narrow = checkpoint::read_safetensors(c.narrow.out_dir / kProjectorFile).tensors;
  EXPECT_EQ(narrow.at("0.weight").sizes(), (std::vector<std::int64_t>{32, 64}));
  EXPECT_EQ(narrow.at("2.weight").sizes(), (std::vector<std::int64_t>{32, 32}));

  EXPECT_NE(c.refusal.find("max_position_embeddings 256"), std::string::npos) << c.refusal;
  ASSERT_TRUE(c.finetune_summary.train.complete);
  EXPECT_EQ(c.finetune_summary.train.steps, 2);
  EXPECT_TRUE(std::isfinite(c.finetune_summary.train.final_train_loss));
  // Every trained sample had 6 frames: more than 6 x 49 positions each.
  EXPECT_GT(c.finetune_summary.train.tokens, 2 * 2 * 6 * 49);

  // The adapter in the PEFT layout: every target of both layers, A (r, in), B (out, r).
  const fs::path adapter = c.finetune.out_dir / kAdapterDir;
  const auto cfg = llm::read_lora_config(adapter);
  EXPECT_EQ(cfg.r, 128);
  EXPECT_EQ(cfg.target_modules, c.paper.lora.target_modules);
  const auto ad = checkpoint::read_safetensors(adapter / "adapter_model.safetensors").tensors;
  EXPECT_EQ(ad.size(), 2u * 7u * 2u);
  const std::string l1 = "base_model.model.model.layers.1.";
  EXPECT_EQ(ad.at(l1 + "self_attn.q_proj.lora_A.weight").sizes(), (std::vector<std::int64_t>{128, 64}));
  EXPECT_EQ(ad.at(l1 + "self_attn.q_proj.lora_B.weight").sizes(), (std::vector<std::int64_t>{64, 128}));
  EXPECT_EQ(ad.at(l1 + "mlp.down_proj.lora_A.weight").sizes(), (std::vector<std::int64_t>{128, 192}));
  EXPECT_EQ(ad.at(l1 + "mlp.gate_proj.lora_B.weight").sizes(), (std::vector<std::int64_t>{192, 128}));
  // Two steps moved B off zero (the adapter trains).
  EXPECT_GT(ad.at(l1 + "mlp.down_proj.lora_B.weight").abs().max().item<double>(), 0.0);
}

// Answers from the saved folder: base LLM (safetensors shards) + projector + PEFT adapter, greedy
// with the KV cache over a two-context prompt. The fixture embeds 1000 tokens and the vocabulary has
// 400 (load_llm_folder accepts a smaller tokenizer): ids the tokenizer lacks must not be chosen.
TEST(PaperPath, AnswersFromTheFinetunedFolder) {
  RAGRUSS_REQUIRE_SHARED(llama, kLlamaFixture);
  RAGRUSS_REQUIRE_SHARED(clip, kClipFixture);
  const Chain& c = chain(llama, clip);
  ASSERT_TRUE(c.finetune_summary.train.complete);
  VlmModel m = load_vlm(c.finetune.out_dir, c.load);
  EXPECT_TRUE(fs::equivalent(m.llm_dir, c.llm_st)) << m.llm_dir;
  EXPECT_EQ(m.llm->config().vocab_size, 1000);
  EXPECT_LT(m.tokenizer->vocab_size(), 1000);
  const auto sample = dataset::read_conversations(c.w.dataset / "c_test.jsonl").at(0);
  const auto prompt = dataset::build_prompt(sample, 2, dataset::task_description(c.w.wf, m.spec.prompt), m.spec.prompt);
  ASSERT_EQ(prompt.frames.size(), 6u);
  const auto feats = features::FeatureFile::open(c.features);
  const auto gen = generate_turns(m, prompt.conversations, feats.patch_tokens(prompt.frames), 8);
  ASSERT_EQ(gen.texts.size(), 3u);
  const auto conv = m.tokenize(prompt.conversations);
  // The first prefill is the first human turn: its text and 6 x 49 visual positions.
  EXPECT_GT(gen.prompt_tokens, 6 * 49);
  EXPECT_LE(gen.prompt_tokens, static_cast<std::int64_t>(conv.input_ids.size()) + 6 * 48);
  for (const auto& t : gen.tokens) {
    EXPECT_LE(t.size(), 8u);
    for (auto id : t) EXPECT_LT(id, m.tokenizer->vocab_size());
  }
}

// The same folder with the untrained lm_head rows a padded vocabulary has (ids 400..999 here, which
// no piece of the tokenizer names) scoring above the real ones, as they can after fine-tuning: greedy
// answers must still choose among the tokenizer's ids (eval-answers otherwise dies decoding them).
TEST(PaperPath, AnswersNeverChooseIdsTheTokenizerLacks) {
  RAGRUSS_REQUIRE_SHARED(llama, kLlamaFixture);
  RAGRUSS_REQUIRE_SHARED(clip, kClipFixture);
  const Chain& c = chain(llama, clip);
  ASSERT_TRUE(c.finetune_summary.train.complete);
  VlmModel m = load_vlm(c.finetune.out_dir, c.load);
  const std::int64_t pieces = m.tokenizer->vocab_size(), rows = m.llm->config().vocab_size;
  ASSERT_LT(2 * pieces, rows + 1);
  {
    torch::NoGradGuard no_grad;
    at::Tensor w = m.llm->lm_head->weight;  // (V, D)
    // Row pieces + i = 10 x row i: wherever a real id has a positive logit, an unnamed one beats it.
    w.narrow(0, pieces, rows - pieces).copy_(10.0 * w.narrow(0, 0, rows - pieces));
  }
  const auto sample = dataset::read_conversations(c.w.dataset / "c_test.jsonl").at(0);
  const auto prompt = dataset::build_prompt(sample, 2, dataset::task_description(c.w.wf, m.spec.prompt), m.spec.prompt);
  const auto feats = features::FeatureFile::open(c.features);
  GeneratedTurns gen;
  const std::string e =
      error_of([&] { gen = generate_turns(m, prompt.conversations, feats.patch_tokens(prompt.frames), 8); });
  ASSERT_EQ(e, "");
  ASSERT_EQ(gen.texts.size(), 3u);
  for (const auto& t : gen.tokens)
    for (auto id : t) EXPECT_LT(id, pieces);
}

}  // namespace
}  // namespace ragruss::vlm
