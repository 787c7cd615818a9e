#include "ragruss/llm/lora.h"

#include <gtest/gtest.h>

#include "llm_test_util.h"
#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace ragruss::llm {
namespace {

using test::max_abs_diff;
using test::tiny_config;

LoraOptions no_dropout() {
  LoraOptions o;
  o.r = 4;
  o.alpha = 8;
  o.dropout = 0.0;
  return o;
}

void randomise_b(LlamaForCausalLM& model) {
  torch::NoGradGuard no_grad;
  for (auto& p : model->named_parameters())
    if (p.key().find("lora_B") != std::string::npos) p.value().normal_(0.0, 0.05);
}

at::Tensor ids() { return torch::arange(3, 23, at::kLong).view({2, 10}); }

TEST(Lora, FreshAdaptersLeaveLogitsUnchanged) {
  LlamaForCausalLM model = make_llama(tiny_config(), 21);
  torch::NoGradGuard no_grad;
  at::Tensor before = model->forward(ids());
  EXPECT_EQ(apply_lora(model, no_dropout()), 2 * 7);
  EXPECT_LT(max_abs_diff(model->forward(ids()), before), 1e-7);
  // A kaiming-uniform (a = sqrt(5)): |A| <= 1/sqrt(in), B zero.
  auto* q = model->model->layers[0]->as<LlamaDecoderLayer>()->self_attn->q_proj.get();
  ASSERT_TRUE(q->has_lora());
  EXPECT_EQ(q->lora_A->weight.sizes(), (std::vector<std::int64_t>{4, 32}));
  EXPECT_EQ(q->lora_B->weight.sizes(), (std::vector<std::int64_t>{32, 4}));
  EXPECT_LE(q->lora_A->weight.abs().max().item<double>(), 1.0 / std::sqrt(32.0));
  EXPECT_GT(q->lora_A->weight.abs().max().item<double>(), 0.5 / std::sqrt(32.0));
  EXPECT_EQ(q->lora_B->weight.abs().max().item<double>(), 0.0);
  EXPECT_DOUBLE_EQ(q->lora_scaling(), 2.0);
}

TEST(Lora, TrainingStepChangesOnlyAdapters) {
  LlamaForCausalLM model = make_llama(tiny_config(), 22);
  LoraOptions o = no_dropout();
  o.dropout = 0.1;
  o.target_modules = {"q_proj", "v_proj"};
  o.modules_to_save = {"model.norm"};
  EXPECT_EQ(apply_lora(model, o), 4);
  std::map<std::string, at::Tensor> before;
  std::vector<at::Tensor> trainable;
  for (auto& p : model->named_parameters()) {
    before[p.key()] = p.value().detach().clone();
    const bool should_train = p.key().find("lora_") != std::string::npos || p.key() == "model.norm.weight";
    EXPECT_EQ(p.value().requires_grad(), should_train) << p.key();
    if (p.value().requires_grad()) trainable.push_back(p.value());
  }
  model->train();
  torch::optim::AdamW opt(trainable, torch::optim::AdamWOptions(1e-2));
  at::Tensor labels = ids();
  at::Tensor loss = causal_lm_loss(model->forward(ids()), labels);
  loss.backward();
  opt.step();
  for (auto& p : model->named_parameters()) {
    const bool changed = !p.value().detach().equal(before[p.key()]);
    EXPECT_EQ(changed, p.value().requires_grad()) << p.key();
  }
}

TEST(Lora, MergedEqualsUnmergedAndExportLoads) {
  LlamaForCausalLM model = make_llama(tiny_config(), 23);
  apply_lora(model, no_dropout());
  randomise_b(model);
  model->eval();
  torch::NoGradGuard no_grad;
  at::Tensor base_check = model->forward(ids());
  EXPECT_EQ(merge_lora(model), 14);
  EXPECT_EQ(model->named_parameters().find("model.layers.0.self_attn.q_proj.lora_A.weight"), nullptr);
  at::Tensor merged = model->forward(ids());
  EXPECT_LT(max_abs_diff(merged, base_check), 1e-5);

  ragruss::test::TempDir dir;
  export_hf_folder(model, dir / "merged");
  EXPECT_TRUE(fs::exists(dir / "merged" / "config.json"));
  LlamaForCausalLM reloaded = load_llama(dir / "merged");
  EXPECT_LT(max_abs_diff(reloaded->forward(ids()), merged), 1e-6);
}

TEST(Lora, ExportRefusesUnmergedAdapters) {
  LlamaForCausalLM model = make_llama(tiny_config(), 24);
  apply_lora(model, no_dropout());
  ragruss::test::TempDir dir;
  EXPECT_THROW(export_hf_folder(model, dir / "m"), Error);
}

TEST(Lora, PeftLayoutAndRoundTrip) {
  LlamaForCausalLM model = make_llama(tiny_config(), 25);
  LoraOptions o = no_dropout();
  o.dropout = 0.05;
  apply_lora(model, o);
  randomise_b(model);
  ragruss::test::TempDir dir;
  save_lora(model, o, dir / "adapter", "lmsys/vicuna-7b-v1.5");

  auto cfg = nlohmann::json::parse(read_text_file(dir / "adapter" / "adapter_config.json"));
  EXPECT_EQ(cfg["peft_type"], "LORA");
  EXPECT_EQ(cfg["task_type"], "CAUSAL_LM");
  EXPECT_EQ(cfg["r"], 4);
  EXPECT_EQ(cfg["lora_alpha"], 8);
  EXPECT_DOUBLE_EQ(cfg["lora_dropout"].get<double>(), 0.05);
  EXPECT_EQ(cfg["bias"], "none");
  EXPECT_EQ(cfg["fan_in_fan_out"], false);
  EXPECT_EQ(cfg["inference_mode"], true);
  EXPECT_EQ(cfg["base_model_name_or_path"], "lmsys/vicuna-7b-v1.5");
  EXPECT_EQ(cfg["target_modules"].size(), 7u);

  auto st = checkpoint::read_safetensors(dir / "adapter" / "adapter_model.safetensors");
  EXPECT_EQ(st.tensors.size(), 2u * 7u * 2u);  // 2 layers x 7 projections x (A, B)
  ASSERT_TRUE(st.tensors.count("base_model.model.model.layers.0.self_attn.q_proj.lora_A.weight"));
  ASSERT_TRUE(st.tensors.count("base_model.model.model.layers.1.mlp.down_proj.lora_B.weight"));
  EXPECT_EQ(st.tensors.at("base_model.model.model.layers.0.self_attn.k_proj.lora_B.weight").sizes(),
            (std::vector<std::int64_t>{16, 4}));  // (kv_heads * head_dim, r)
  for (const auto& [key, t] : st.tensors) EXPECT_EQ(key.find("default"), std::string::npos) << key;

  model->eval();
  torch::NoGradGuard no_grad;
  at::Tensor expected = model->forward(ids());
  LlamaForCausalLM fresh = make_llama(tiny_config(), 25);  // same base weights
  LoraOptions loaded = load_lora(fresh, dir / "adapter");
  EXPECT_EQ(loaded.r, 4);
  EXPECT_DOUBLE_EQ(loaded.alpha, 8.0);
  EXPECT_EQ(loaded.target_modules, o.target_modules);
  fresh->eval();
  EXPECT_LT(max_abs_diff(fresh->forward(ids()), expected), 1e-6);
}

TEST(Lora, BadAdapters) {
  LlamaForCausalLM model = make_llama(tiny_config(), 26);
  LoraOptions o = no_dropout();
  o.target_modules = {"q_proj", "qkv_proj"};
  EXPECT_THROW(apply_lora(model, o), Error);

  LlamaForCausalLM a = make_llama(tiny_config(), 27);
  apply_lora(a, no_dropout());
  ragruss::test::TempDir dir;
  save_lora(a, no_dropout(), dir / "ad", "base");
  // A config whose rank disagrees with the tensors.
  auto cfg = nlohmann::json::parse(read_text_file(dir / "ad" / "adapter_config.json"));
  cfg["r"] = 2;
  write_file_atomic(dir / "ad" / "adapter_config.json", cfg.dump());
  LlamaForCausalLM b = make_llama(tiny_config(), 27);
  EXPECT_THROW(load_lora(b, dir / "ad"), Error);
  cfg["r"] = 4;
  cfg["peft_type"] = "IA3";
  write_file_atomic(dir / "ad" / "adapter_config.json", cfg.dump());
  LlamaForCausalLM c = make_llama(tiny_config(), 27);
  try {
    load_lora(c, dir / "ad");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("peft_type"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace ragruss::llm
