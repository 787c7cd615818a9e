#include "ragruss/llm/llama.h"

#include <gtest/gtest.h>

#include <fstream>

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

const char* kFixture = "fixtures/hf_tiny/llama";

checkpoint::TensorMap expected_tensors(const fs::path& dir) {
  return checkpoint::read_safetensors(dir / "expected.safetensors").tensors;
}

// A copy of the fixture holding only the listed files (so the loader cannot pick another format).
fs::path copy_fixture(const fs::path& from, const fs::path& to, const std::vector<std::string>& files) {
  fs::create_directories(to);
  for (const auto& f : files) fs::copy_file(from / f, to / f);
  return to;
}

void expect_error_containing(const std::function<void()>& f, const std::vector<std::string>& parts) {
  try {
    f();
    FAIL() << "no error thrown";
  } catch (const Error& e) {
    const std::string what = e.what();
    for (const auto& p : parts) EXPECT_NE(what.find(p), std::string::npos) << "message lacks \"" << p << "\": " << what;
    EXPECT_EQ(what.find('\n'), std::string::npos) << "one line expected: " << what;
  }
}

TEST(LlamaFixture, SafetensorsShardsMatchExpectedLogits) {
  RAGRUSS_REQUIRE_SHARED(dir, kFixture);
  auto expected = expected_tensors(dir);
  LlamaForCausalLM model = load_llama(dir);
  torch::NoGradGuard no_grad;
  at::Tensor logits = model->forward(expected.at("input_ids"));
  ASSERT_EQ(logits.sizes(), expected.at("logits").sizes());
  EXPECT_EQ(logits.scalar_type(), at::kFloat);
  EXPECT_LT(max_abs_diff(logits, expected.at("logits")), 1e-4);
}

TEST(LlamaFixture, BinShardsMatchExpectedLogits) {
  RAGRUSS_REQUIRE_SHARED(dir, kFixture);
  ragruss::test::TempDir tmp;
  const fs::path bin = copy_fixture(dir, tmp / "bin",
                                    {"config.json", "pytorch_model-00001-of-00002.bin",
                                     "pytorch_model-00002-of-00002.bin", "pytorch_model.bin.index.json"});
  auto expected = expected_tensors(dir);
  LlamaForCausalLM model = load_llama(bin);  // the .bin shards also hold rotary_emb.inv_freq, skipped
  torch::NoGradGuard no_grad;
  EXPECT_LT(max_abs_diff(model->forward(expected.at("input_ids")), expected.at("logits")), 1e-4);
}

TEST(LlamaFixture, SingleSafetensorsFileAndBf16) {
  RAGRUSS_REQUIRE_SHARED(dir, kFixture);
  ragruss::test::TempDir tmp;
  // One model.safetensors written from the shards: the unsharded layout.
  auto folder = checkpoint::open_hf_folder(dir);
  auto weights = checkpoint::load_hf_weights(folder);
  fs::create_directories(tmp / "single");
  checkpoint::write_safetensors(tmp / "single" / "model.safetensors", weights);
  fs::copy_file(dir / "config.json", tmp / "single" / "config.json");
  auto expected = expected_tensors(dir);
  torch::NoGradGuard no_grad;
  LlamaForCausalLM fp32 = load_llama(tmp / "single");
  EXPECT_LT(max_abs_diff(fp32->forward(expected.at("input_ids")), expected.at("logits")), 1e-4);

  LlamaLoadOptions bf16_options;
  bf16_options.precision = "bf16";
  bf16_options.bf16_matmul = "native";  // libtorch bf16 kernels (emulated mode: precision_test.cpp)
  LlamaForCausalLM bf16 = load_llama(tmp / "single", bf16_options);
  EXPECT_EQ(bf16->dtype(), at::kBFloat16);
  at::Tensor logits = bf16->forward(expected.at("input_ids"));
  EXPECT_EQ(logits.scalar_type(), at::kFloat);
  // bf16 keeps ~3 significant digits: close to fp32, and the same top token almost everywhere.
  const double scale = expected.at("logits").abs().max().item<double>();
  EXPECT_LT(max_abs_diff(logits, expected.at("logits")), 0.05 * scale + 0.05);
  const double agree = (logits.argmax(-1) == expected.at("logits").argmax(-1)).to(at::kFloat).mean().item<double>();
  EXPECT_GE(agree, 0.8);
}

TEST(LlamaFixture, ConfigIsRead) {
  RAGRUSS_REQUIRE_SHARED(dir, kFixture);
  LlamaForCausalLM model = load_llama(dir);
  const auto& c = model->config();
  EXPECT_EQ(c.hidden_size, 64);
  EXPECT_EQ(c.num_hidden_layers, 2);
  EXPECT_EQ(c.vocab_size, 1000);
  EXPECT_EQ(c.kv_heads(), 4);
  EXPECT_DOUBLE_EQ(c.rms_norm_eps, 1e-5);
  // Parameter names are the HF keys.
  auto params = model->named_parameters();
  EXPECT_NE(params.find("model.layers.1.self_attn.o_proj.weight"), nullptr);
  EXPECT_NE(params.find("lm_head.weight"), nullptr);
  EXPECT_NE(params.find("model.norm.weight"), nullptr);
}

TEST(LlamaBadInput, ShapesDisagreeWithConfig) {
  RAGRUSS_REQUIRE_SHARED(dir, kFixture);
  ragruss::test::TempDir tmp;
  const fs::path d = copy_fixture(
      dir, tmp / "m",
      {"model-00001-of-00002.safetensors", "model-00002-of-00002.safetensors", "model.safetensors.index.json"});
  auto cfg = nlohmann::json::parse(read_text_file(dir / "config.json"));
  cfg["intermediate_size"] = 128;
  write_file_atomic(d / "config.json", cfg.dump());
  expect_error_containing([&] { load_llama(d); }, {d.string(), "mlp.gate_proj.weight"});
}

TEST(LlamaBadInput, MissingKey) {
  RAGRUSS_REQUIRE_SHARED(dir, kFixture);
  ragruss::test::TempDir tmp;
  auto weights = checkpoint::load_hf_weights(checkpoint::open_hf_folder(dir));
  weights.erase("model.layers.1.mlp.up_proj.weight");
  fs::create_directories(tmp / "m");
  checkpoint::write_safetensors(tmp / "m" / "model.safetensors", weights);
  fs::copy_file(dir / "config.json", tmp / "m" / "config.json");
  expect_error_containing([&] { load_llama(tmp / "m"); }, {"model.layers.1.mlp.up_proj.weight"});
}

TEST(LlamaBadInput, UnsupportedModelTypeAndRopeScaling) {
  nlohmann::json good = {{"model_type", "llama"},  {"hidden_size", 64},       {"num_attention_heads", 4},
                         {"num_hidden_layers", 2}, {"intermediate_size", 96}, {"vocab_size", 100}};
  EXPECT_NO_THROW(config_from_hf_json(good, "config.json"));
  auto bad = good;
  bad["model_type"] = "mistral";
  expect_error_containing([&] { config_from_hf_json(bad, "x/config.json"); },
                          {"x/config.json", "model_type", "mistral"});
  bad = good;
  bad["rope_scaling"] = {{"type", "linear"}, {"factor", 2.0}};
  expect_error_containing([&] { config_from_hf_json(bad, "x/config.json"); }, {"rope_scaling"});
  bad = good;
  bad["rope_scaling"] = nullptr;  // explicit null is plain rotary
  EXPECT_NO_THROW(config_from_hf_json(bad, "config.json"));
  bad = good;
  bad["hidden_size"] = "wide";
  expect_error_containing([&] { config_from_hf_json(bad, "x/config.json"); }, {"hidden_size", "expected an integer"});
  bad = good;
  bad["num_attention_heads"] = 5;
  expect_error_containing([&] { config_from_hf_json(bad, "x/config.json"); }, {"num_attention_heads"});
  bad = good;
  bad.erase("model_type");
  expect_error_containing([&] { config_from_hf_json(bad, "x/config.json"); }, {"model_type"});
}

TEST(LlamaBadInput, UnsupportedModelTypeInFolder) {
  RAGRUSS_REQUIRE_SHARED(dir, kFixture);
  ragruss::test::TempDir tmp;
  const fs::path d = copy_fixture(
      dir, tmp / "m",
      {"model-00001-of-00002.safetensors", "model-00002-of-00002.safetensors", "model.safetensors.index.json"});
  auto cfg = nlohmann::json::parse(read_text_file(dir / "config.json"));
  cfg["model_type"] = "gpt2";
  write_file_atomic(d / "config.json", cfg.dump());
  expect_error_containing([&] { load_llama(d); }, {"config.json", "model_type", "gpt2"});
}

TEST(Llama, EmbedsForwardEqualsIdsForward) {
  LlamaForCausalLM model = make_llama(tiny_config(), 1);
  torch::NoGradGuard no_grad;
  at::Tensor ids = torch::randint(3, 97, {2, 9}, at::kLong);
  EXPECT_LT(max_abs_diff(model->forward(ids), model->forward_embeds(model->embed(ids))), 1e-6);
}

TEST(Llama, GroupedQueryAttentionEqualsRepeatedHeads) {
  // A GQA model equals the full multi-head model whose key/value heads are repeated per group.
  LlamaConfig gqa_config = tiny_config(2);
  LlamaForCausalLM gqa = make_llama(gqa_config, 2);
  LlamaForCausalLM mha = make_llama(tiny_config(4), 3);
  torch::NoGradGuard no_grad;
  auto mha_params = mha->named_parameters();
  const std::int64_t dh = gqa_config.head_dim(), groups = 2;
  for (auto& p : gqa->named_parameters()) {
    at::Tensor src = p.value();
    const std::string& name = p.key();
    if (name.find("k_proj") != std::string::npos || name.find("v_proj") != std::string::npos) {
      src = src.view({2, 1, dh, -1}).expand({2, groups, dh, src.size(1)}).reshape({4 * dh, src.size(1)});
    }
    mha_params[name].copy_(src);
  }
  at::Tensor ids = torch::randint(3, 97, {2, 11}, at::kLong);
  EXPECT_LT(max_abs_diff(gqa->forward(ids), mha->forward(ids)), 1e-5);
}

TEST(Llama, TiedEmbeddings) {
  LlamaForCausalLM model = make_llama(tiny_config(2, /*tied=*/true), 4);
  auto params = model->named_parameters();
  EXPECT_EQ(params.find("lm_head.weight"), nullptr);
  torch::NoGradGuard no_grad;
  at::Tensor ids = torch::randint(3, 97, {1, 5}, at::kLong);
  at::Tensor h = model->hidden(model->embed(ids));
  at::Tensor expected = at::matmul(h, model->model->embed_tokens->weight.t());
  EXPECT_LT(max_abs_diff(model->forward(ids), expected), 1e-5);
}

TEST(Llama, CacheStepsEqualFullForward) {
  for (std::int64_t capacity : {0, 32}) {
    LlamaForCausalLM model = make_llama(tiny_config(), 5);
    torch::NoGradGuard no_grad;
    at::Tensor ids = torch::randint(3, 97, {2, 10}, at::kLong);
    at::Tensor full = model->forward(ids);
    KvCache cache = model->make_cache(capacity);
    at::Tensor a = model->forward(ids.narrow(1, 0, 6), {}, &cache);
    at::Tensor b = model->forward(ids.narrow(1, 6, 1), {}, &cache);
    at::Tensor c = model->forward(ids.narrow(1, 7, 3), {}, &cache);
    EXPECT_EQ(cache.length(), 10);
    EXPECT_LT(max_abs_diff(at::cat({a, b, c}, 1), full), 1e-5) << "capacity " << capacity;
  }
}

TEST(Llama, PaddingLeftAndRightEqualsUnbatched) {
  LlamaForCausalLM model = make_llama(tiny_config(), 6);
  torch::NoGradGuard no_grad;
  at::Tensor a = torch::randint(3, 97, {1, 7}, at::kLong), b = torch::randint(3, 97, {1, 4}, at::kLong);
  at::Tensor la = model->forward(a), lb = model->forward(b);
  at::Tensor pad = at::zeros({1, 3}, at::kLong);
  // Left padding.
  at::Tensor ids = at::cat({a, at::cat({pad, b}, 1)}, 0);
  at::Tensor mask = at::ones({2, 7}, at::kLong);
  mask[1].narrow(0, 0, 3).zero_();
  at::Tensor out = model->forward(ids, mask);
  EXPECT_TRUE(at::isfinite(out).all().item<bool>());
  EXPECT_LT(max_abs_diff(out[0], la[0]), 1e-5);
  EXPECT_LT(max_abs_diff(out[1].narrow(0, 3, 4), lb[0]), 1e-5);
  // Right padding.
  ids = at::cat({a, at::cat({b, pad}, 1)}, 0);
  mask = at::ones({2, 7}, at::kLong);
  mask[1].narrow(0, 4, 3).zero_();
  out = model->forward(ids, mask);
  EXPECT_LT(max_abs_diff(out[0], la[0]), 1e-5);
  EXPECT_LT(max_abs_diff(out[1].narrow(0, 0, 4), lb[0]), 1e-5);
}

TEST(Llama, BadForwardInput) {
  LlamaForCausalLM model = make_llama(tiny_config(), 7);
  torch::NoGradGuard no_grad;
  EXPECT_THROW(model->forward(at::full({1, 3}, 97, at::kLong)), Error);  // id outside the vocabulary
  EXPECT_THROW(model->forward(at::ones({1, 3}, at::kLong), at::ones({1, 4}, at::kLong)), Error);
  EXPECT_THROW(model->forward(at::ones({1, 65}, at::kLong)), Error);  // beyond max_position_embeddings
  EXPECT_THROW(model->forward_embeds(at::zeros({1, 3, 31})), Error);
}

TEST(Llama, CausalLmLossIgnoresLabels) {
  at::Tensor logits = torch::randn({1, 4, 5});
  at::Tensor labels =
      torch::tensor(std::vector<std::int64_t>{kIgnoreIndex, 2, kIgnoreIndex, 4}, at::kLong).view({1, 4});
  // Position 0 predicts label 2, position 2 predicts label 4; the others carry no loss.
  at::Tensor expected = (at::cross_entropy_loss(logits[0][0].view({1, 5}), torch::tensor({2}, at::kLong)) +
                         at::cross_entropy_loss(logits[0][2].view({1, 5}), torch::tensor({4}, at::kLong))) /
                        2;
  EXPECT_NEAR(causal_lm_loss(logits, labels).item<double>(), expected.item<double>(), 1e-6);
}

}  // namespace
}  // namespace ragruss::llm

namespace ragruss::llm {
namespace {

TEST(LlamaConfigYaml, ShippedTinyConfigLoads) {
  const auto file = ragruss::test::source_dir() / "configs" / "models" / "llm_tiny.yaml";
  LlamaConfig c = config::load<LlamaConfig>(file);
  EXPECT_EQ(c.hidden_size, 128);
  EXPECT_EQ(c.vocab_size, 1000);
  // config.json round trip of the same architecture.
  LlamaConfig back = config_from_hf_json(config_to_hf_json(c, "float32"), "export");
  EXPECT_EQ(config::to_yaml(back).size(), config::to_yaml(c).size());
  EXPECT_EQ(back.intermediate_size, c.intermediate_size);
  EXPECT_EQ(back.kv_heads(), c.kv_heads());
  // Strict: a head count that does not divide the width names the key path.
  config::Document doc = config::load_file(file);
  config::apply_set(doc, "num_attention_heads=5");
  LlamaConfig bad;
  EXPECT_THROW(config::read(doc, bad), Error);
}

}  // namespace
}  // namespace ragruss::llm
