#include "ragruss/llm/generate.h"

#include <ATen/CPUGeneratorImpl.h>
#include <gtest/gtest.h>

#include "llm_test_util.h"
#include "ragruss/checkpoint/checkpoint.h"
#include "support/test_support.h"

namespace ragruss::llm {
namespace {

using test::tiny_config;

std::vector<std::int64_t> row(const at::Tensor& t, std::int64_t i = 0) {
  at::Tensor r = t[i].contiguous().to(at::kCPU);
  return {r.data_ptr<std::int64_t>(), r.data_ptr<std::int64_t>() + r.numel()};
}

TEST(GenerateFixture, GreedyMatchesExpectedWithAndWithoutCache) {
  RAGRUSS_REQUIRE_SHARED(dir, "fixtures/hf_tiny/llama");
  auto expected = checkpoint::read_safetensors(dir / "expected.safetensors").tensors;
  LlamaForCausalLM model = load_llama(dir);
  const at::Tensor prompt = expected.at("input_ids"), greedy = expected.at("greedy_ids");
  GenerateOptions o;
  o.max_new_tokens = greedy.size(1) - prompt.size(1);
  o.stop_at_eos = false;
  for (bool cache : {true, false}) {
    for (std::int64_t capacity : {0, 64}) {
      o.use_cache = cache;
      o.cache_capacity = capacity;
      GenerateResult r = generate(model, prompt, {}, o);
      EXPECT_EQ(row(r.sequences), row(greedy)) << "cache " << cache << " capacity " << capacity;
    }
  }
}

TEST(Generate, TokenIdsParseFromACommaList) {
  EXPECT_EQ(parse_token_ids("1,22,-3"), (std::vector<std::int64_t>{1, 22, -3}));
  EXPECT_NE(ragruss::test::error_of([] { parse_token_ids("1,x,3"); }).find("\"x\" is not an integer"),
            std::string::npos);
  EXPECT_NE(ragruss::test::error_of([] { parse_token_ids("1,,3"); }).find("\"\" is not an integer"), std::string::npos);
  EXPECT_NE(ragruss::test::error_of([] { parse_token_ids(""); }).find("no token ids"), std::string::npos);
}

TEST(Generate, BatchedLeftPaddedEqualsSingle) {
  LlamaForCausalLM model = make_llama(tiny_config(), 11);
  std::vector<std::vector<std::int64_t>> prompts = {{5, 9, 13, 40, 41, 42}, {7, 8}, {60, 61, 62, 63}};
  GenerateOptions o;
  o.max_new_tokens = 8;
  o.stop_at_eos = false;
  auto [ids, mask] = left_pad(prompts, model->config().pad_token_id);
  for (bool cache : {true, false}) {
    o.use_cache = cache;
    GenerateResult batch = generate(model, ids, mask, o);
    for (std::size_t i = 0; i < prompts.size(); ++i) {
      at::Tensor single = torch::tensor(prompts[i], at::kLong).view({1, -1});
      GenerateResult one = generate(model, single, {}, o);
      EXPECT_EQ(batch.new_tokens[i], one.new_tokens[0]) << "prompt " << i << " cache " << cache;
    }
  }
}

TEST(Generate, StopTokensEndSequences) {
  LlamaForCausalLM model = make_llama(tiny_config(), 12);
  at::Tensor prompt = torch::tensor({3, 4, 5}, at::kLong).view({1, 3});
  GenerateOptions o;
  o.max_new_tokens = 10;
  o.stop_at_eos = false;
  GenerateResult free_run = generate(model, prompt, {}, o);
  ASSERT_EQ(free_run.new_tokens[0].size(), 10u);
  const std::int64_t stop = free_run.new_tokens[0][3];
  auto first = std::find(free_run.new_tokens[0].begin(), free_run.new_tokens[0].end(), stop);
  const auto expected_length = static_cast<std::size_t>(first - free_run.new_tokens[0].begin()) + 1;
  o.stop_token_ids = {stop};
  GenerateResult stopped = generate(model, prompt, {}, o);
  EXPECT_EQ(stopped.new_tokens[0].size(), expected_length);
  EXPECT_EQ(stopped.new_tokens[0].back(), stop);
  // EOS from the model config stops too.
  LlamaConfig c = tiny_config();
  c.eos_token_id = stop;
  o.stop_token_ids.clear();
  o.stop_at_eos = true;
  LlamaForCausalLM same = make_llama(c, 12);
  EXPECT_EQ(generate(same, prompt, {}, o).new_tokens[0].size(), expected_length);
  o.max_new_tokens = 0;
  EXPECT_TRUE(generate(model, prompt, {}, o).new_tokens[0].empty());
}

TEST(Generate, SamplingIsSeededAndTopPNarrowsToGreedy) {
  LlamaForCausalLM model = make_llama(tiny_config(), 13);
  at::Tensor prompt = torch::tensor({3, 4, 5}, at::kLong).view({1, 3});
  GenerateOptions o;
  o.max_new_tokens = 12;
  o.stop_at_eos = false;
  o.temperature = 1.5;
  o.seed = 42;
  auto a = generate(model, prompt, {}, o).new_tokens[0];
  auto b = generate(model, prompt, {}, o).new_tokens[0];
  EXPECT_EQ(a, b);
  o.seed = 43;
  auto c = generate(model, prompt, {}, o).new_tokens[0];
  EXPECT_NE(a, c);  // 12 draws at a high temperature over 97 tokens
  // Sampling with and without the cache draws the same tokens.
  o.use_cache = false;
  EXPECT_EQ(generate(model, prompt, {}, o).new_tokens[0], c);
  o.use_cache = true;
  // A tiny nucleus holds only the most likely token: sampling equals greedy.
  o.top_p = 1e-6;
  auto nucleus = generate(model, prompt, {}, o).new_tokens[0];
  GenerateOptions greedy = o;
  greedy.temperature = 0.0;
  EXPECT_EQ(nucleus, generate(model, prompt, {}, greedy).new_tokens[0]);
}

TEST(Generate, TopPKeepsTheSmallestNucleus) {
  // probs 0.5, 0.3, 0.15, 0.05: top_p 0.7 keeps the first two.
  at::Tensor logits = at::log(torch::tensor({0.05, 0.5, 0.15, 0.3}, at::kFloat)).view({1, 4});
  at::Generator gen = at::detail::createCPUGenerator(1);
  std::vector<int> counts(4, 0);
  for (int i = 0; i < 400; ++i) counts[choose_next_tokens(logits, 1.0, 0.7, gen).item<std::int64_t>()]++;
  EXPECT_EQ(counts[0], 0);
  EXPECT_EQ(counts[2], 0);
  EXPECT_GT(counts[1], counts[3]);
  EXPECT_GT(counts[3], 0);
}

TEST(Generate, FromEmbedsEqualsFromIds) {
  LlamaForCausalLM model = make_llama(tiny_config(), 14);
  at::Tensor prompt = torch::tensor({3, 4, 5, 6}, at::kLong).view({1, 4});
  GenerateOptions o;
  o.max_new_tokens = 6;
  o.stop_at_eos = false;
  at::Tensor embeds;
  {
    torch::NoGradGuard no_grad;
    embeds = model->embed(prompt);
  }
  EXPECT_EQ(generate_from_embeds(model, embeds, {}, o).new_tokens, generate(model, prompt, {}, o).new_tokens);
}

}  // namespace
}  // namespace ragruss::llm
