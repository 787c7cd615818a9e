// `ragruss tokenize` and `ragruss generate` end to end.
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "ragruss/checkpoint/checkpoint.h"
#include "support/test_support.h"

namespace ragruss {
namespace {

TEST(TokenizeCommand, PrintsIdsWithBos) {
  RAGRUSS_REQUIRE_SHARED(file, "reference/llama2/tokenizer.model");
  auto r = test::run_ragruss("tokenize --tokenizer " + file.string() + " --text 'Hello world'");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("ids: 1 15043 3186\n"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("pieces: <s> \xE2\x96\x81Hello \xE2\x96\x81world"), std::string::npos) << r.output;
  r = test::run_ragruss("tokenize --tokenizer " + file.string() + " --text Hello --no-bos");
  EXPECT_NE(r.output.find("ids: 15043\n"), std::string::npos) << r.output;
  r = test::run_ragruss("tokenize --tokenizer /nonexistent/tokenizer.model --text Hello");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("/nonexistent/tokenizer.model"), std::string::npos) << r.output;
}

TEST(GenerateCommand, GreedyIdsAndLogitsDump) {
  RAGRUSS_REQUIRE_SHARED(dir, "fixtures/hf_tiny/llama");
  auto expected = checkpoint::read_safetensors(dir / "expected.safetensors").tensors;
  const at::Tensor prompt = expected.at("input_ids"), greedy = expected.at("greedy_ids");
  std::string ids, want;
  for (std::int64_t i = 0; i < prompt.size(1); ++i)
    ids += (i ? "," : "") + std::to_string(prompt[0][i].item<std::int64_t>());
  for (std::int64_t i = prompt.size(1); i < greedy.size(1); ++i)
    want += " " + std::to_string(greedy[0][i].item<std::int64_t>());
  const auto n = std::to_string(greedy.size(1) - prompt.size(1));
  test::TempDir tmp;
  for (const std::string extra : {"", " --no-cache"}) {
    auto r = test::run_ragruss("generate --model " + dir.string() + " --ids " + ids + " --max-new-tokens " + n + extra +
                               " --dump-logits " + (tmp / "logits.safetensors").string());
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find("generated:" + want + "\n"), std::string::npos) << r.output << " want" << want;
    auto dumped = checkpoint::read_safetensors(tmp / "logits.safetensors").tensors;
    ASSERT_TRUE(dumped.count("logits"));
    EXPECT_EQ(dumped.at("logits").sizes(), expected.at("logits").sizes());
    EXPECT_LT((dumped.at("logits") - expected.at("logits")).abs().max().item<double>(), 1e-4);
  }
  auto bad = test::run_ragruss("generate --model " + dir.string() + " --ids 1,x,3 --max-new-tokens 2");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("--ids"), std::string::npos) << bad.output;
}

TEST(GenerateCommand, Bf16PrecisionModes) {
  RAGRUSS_REQUIRE_SHARED(dir, "fixtures/hf_tiny/llama");
  auto expected = checkpoint::read_safetensors(dir / "expected.safetensors").tensors;
  const at::Tensor prompt = expected.at("input_ids"), greedy = expected.at("greedy_ids");
  std::string ids, want;
  for (std::int64_t i = 0; i < prompt.size(1); ++i)
    ids += (i ? "," : "") + std::to_string(prompt[0][i].item<std::int64_t>());
  for (std::int64_t i = prompt.size(1); i < greedy.size(1); ++i)
    want += " " + std::to_string(greedy[0][i].item<std::int64_t>());
  const std::string base = "generate --model " + dir.string() + " --ids " + ids + " --max-new-tokens " +
                           std::to_string(greedy.size(1) - prompt.size(1)) + " --precision bf16";
  // bf16 reproduces the fp32 greedy tokens on this fixture (llm_test PrecisionFixture); the flag and
  // --set choose the matmul kernels, the log line says which ran.
  for (auto [extra, mode] : {std::pair<std::string, std::string>{" --bf16-matmul emulated", "bf16 (emulated"},
                             {" --bf16-matmul native", "bf16 (native)"},
                             {" --set bf16_matmul=native", "bf16 (native)"},
                             {" --set bf16_matmul=native --bf16-matmul emulated", "bf16 (emulated"}}) {
    auto r = test::run_ragruss(base + extra);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find("generated:" + want + "\n"), std::string::npos) << extra << ": " << r.output;
    EXPECT_NE(r.output.find(mode), std::string::npos) << extra << ": " << r.output;
  }
  auto bad = test::run_ragruss(base + " --bf16-matmul fast");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("--bf16-matmul"), std::string::npos) << bad.output;
  bad = test::run_ragruss(base + " --set bf16_matmul=fast");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("bf16_matmul"), std::string::npos) << bad.output;
}

}  // namespace
}  // namespace ragruss
