// bf16 precision modes of the LLaMA: emulated (bf16 values in fp32 tensors, fp32 GEMM) against fp32
// and against native bf16 (libtorch's bf16 kernels), with and without the KV cache.
#include <c10/core/InferenceMode.h>
#include <gtest/gtest.h>

#include "llm_test_util.h"
#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/compat/cpu.h"
#include "ragruss/core/error.h"
#include "ragruss/llm/generate.h"
#include "ragruss/llm/llama.h"
#include "ragruss/llm/lora.h"
#include "support/test_support.h"

namespace ragruss::llm {
namespace {

using test::max_abs_diff;
using test::tiny_config;

const char* kFixture = "fixtures/hf_tiny/llama";

// Tolerance on logits, as a fraction of the largest fp32 |logit| of the batch. bf16 keeps 8
// significant bits (each stored result rounded by <= 2^-9 relative) and the logits pass through
// some 30 such roundings. Measured on the hf_tiny fixture (max |logit| 1.63, 17 tokens) with
// libtorch 1.13 on an AVX2 CPU: emulated - fp32 0.0105 (0.64%), native - emulated 0.0088 (0.54%),
// native cached - uncached 0.0078 (0.48%: one bf16 ulp at |logit| in [1, 2)), emulated cached -
// uncached 0; on the random tiny model native - emulated 0.0020 at max |logit| 0.45 (0.43%).
// 2% leaves a 3x margin.
constexpr double kBf16LogitTolerance = 0.02;

LlamaLoadOptions bf16(const std::string& matmul) {
  LlamaLoadOptions o;
  o.precision = "bf16";
  o.bf16_matmul = matmul;
  return o;
}

double scale_of(const at::Tensor& fp32_logits) { return fp32_logits.abs().max().item<double>(); }

double top1_agreement(const at::Tensor& a, const at::Tensor& b) {
  return (a.argmax(-1) == b.argmax(-1)).to(at::kFloat).mean().item<double>();
}

bool holds_bf16_values(const at::Tensor& t) { return at::equal(t, t.to(at::kBFloat16).to(at::kFloat)); }

std::vector<std::int64_t> row(const at::Tensor& t) {
  at::Tensor r = t[0].contiguous();
  return {r.data_ptr<std::int64_t>(), r.data_ptr<std::int64_t>() + r.numel()};
}

// Last-position logits (steps, V) along `sequence` (1, T) after its first `prompt_len` tokens: one
// token per step through the KV cache, or the whole prefix recomputed every step.
at::Tensor teacher_forced_logits(LlamaForCausalLM& m, const at::Tensor& sequence, std::int64_t prompt_len, bool cache) {
  c10::InferenceMode guard;
  std::vector<at::Tensor> out;
  const std::int64_t total = sequence.size(1);
  if (cache) {
    KvCache kv = m->make_cache();
    out.push_back(m->forward(sequence.narrow(1, 0, prompt_len), {}, &kv).select(1, prompt_len - 1));
    for (std::int64_t t = prompt_len; t < total - 1; ++t)
      out.push_back(m->forward(sequence.narrow(1, t, 1), {}, &kv).select(1, 0));
  } else {
    for (std::int64_t t = prompt_len; t < total; ++t)
      out.push_back(m->forward(sequence.narrow(1, 0, t)).select(1, t - 1));
  }
  return at::cat(out, 0);
}

TEST(Precision, ResolvesOptions) {
  EXPECT_EQ(resolve_precision({}), Precision::fp32);
  EXPECT_EQ(resolve_precision(bf16("native")), Precision::bf16_native);
  EXPECT_EQ(resolve_precision(bf16("emulated")), Precision::bf16_emulated);
  EXPECT_EQ(resolve_precision(bf16("auto")),
            compat::cpu_has_fast_bf16() ? Precision::bf16_native : Precision::bf16_emulated);
  LlamaLoadOptions fp32_native;
  fp32_native.bf16_matmul = "native";  // ignored for fp32
  EXPECT_EQ(resolve_precision(fp32_native), Precision::fp32);
  LlamaLoadOptions fp16;
  fp16.precision = "fp16";
  for (auto [o, key] : {std::pair{bf16("fast"), "bf16_matmul"}, std::pair{fp16, "precision"}}) {
    try {
      resolve_precision(o);
      ADD_FAILURE() << "no error for " << key;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << e.what();
    }
  }
  EXPECT_EQ(precision_name(Precision::bf16_native), "bf16 (native)");
}

TEST(Precision, RoundToBf16EqualsLibtorchConversion) {
  const float inf = std::numeric_limits<float>::infinity(), nan = std::numeric_limits<float>::quiet_NaN();
  // Ties (1 + 2^-8 rounds to even 1, 1 + 3 * 2^-8 up), the largest finite float (rounds to inf),
  // denormals, signed zeros, infinities.
  std::vector<float> special = {0.0f,
                                -0.0f,
                                1.0f + 1.0f / 256,
                                1.0f + 3.0f / 256,
                                -1.0f - 3.0f / 256,
                                std::numeric_limits<float>::max(),
                                std::numeric_limits<float>::denorm_min(),
                                -1e-40f,
                                inf,
                                -inf,
                                65504.0f,
                                3.14159265f};
  at::Tensor x = at::cat({at::tensor(special), torch::randn({100000}) * 100, torch::randn({7, 33}).t().reshape(-1)});
  const at::Tensor want = x.to(at::kBFloat16).to(at::kFloat);
  const at::Tensor got = round_to_bf16(x);
  EXPECT_TRUE(at::equal(got.view(at::kInt), want.view(at::kInt)));
  EXPECT_TRUE(round_to_bf16(at::tensor({nan})).isnan().item<bool>());
  // Non-contiguous input, and a tensor autograd tracks (gradient passes unchanged).
  at::Tensor m = torch::randn({40, 30});
  EXPECT_TRUE(at::equal(round_to_bf16(m.t()), m.t().to(at::kBFloat16).to(at::kFloat)));
  at::Tensor w = torch::randn({5}, at::TensorOptions().requires_grad(true));
  round_to_bf16(w).sum().backward();
  EXPECT_TRUE(at::equal(w.grad(), torch::ones({5})));
}

TEST(Precision, EmulatedHoldsBf16ValuesInFloat) {
  LlamaForCausalLM e = make_llama(tiny_config(), 31, bf16("emulated"));
  EXPECT_EQ(e->precision(), Precision::bf16_emulated);
  EXPECT_EQ(e->dtype(), at::kFloat);
  LlamaForCausalLM n = make_llama(tiny_config(), 31, bf16("native"));
  EXPECT_EQ(n->dtype(), at::kBFloat16);
  auto native_params = n->named_parameters();
  for (const auto& p : e->named_parameters()) {
    ASSERT_EQ(p.value().scalar_type(), at::kFloat) << p.key();
    EXPECT_TRUE(holds_bf16_values(p.value())) << p.key();
    // The same rounding of the same fp32 draws as native.
    EXPECT_TRUE(at::equal(p.value(), native_params[p.key()].to(at::kFloat))) << p.key();
  }
  // Activations are rounded too: the logits are bf16 values, as native bf16 logits are.
  c10::InferenceMode guard;
  EXPECT_TRUE(holds_bf16_values(e->forward(torch::randint(3, 97, {1, 9}, at::kLong))));
}

TEST(Precision, RandomModelNativeMatchesEmulated) {
  LlamaForCausalLM f = make_llama(tiny_config(), 32);
  LlamaForCausalLM e = make_llama(tiny_config(), 32, bf16("emulated"));
  LlamaForCausalLM n = make_llama(tiny_config(), 32, bf16("native"));
  at::Tensor ids = torch::randint(3, 97, {2, 12}, at::kLong);
  c10::InferenceMode guard;
  const at::Tensor lf = f->forward(ids), le = e->forward(ids), ln = n->forward(ids);
  const double scale = scale_of(lf);
  EXPECT_LT(max_abs_diff(le, lf), kBf16LogitTolerance * scale);
  EXPECT_LT(max_abs_diff(ln, le), kBf16LogitTolerance * scale);
  EXPECT_GT(max_abs_diff(le, lf), 0.0);  // emulation does round
}

TEST(Precision, EmulatedLoraMergeKeepsBf16Values) {
  LlamaForCausalLM e = make_llama(tiny_config(), 33, bf16("emulated"));
  LoraOptions o;
  apply_lora(e, o);
  {
    torch::NoGradGuard no_grad;
    for (auto& p : e->named_parameters())
      if (p.key().find("lora_B") != std::string::npos) p.value().normal_(0.0, 0.1);
  }
  merge_lora(e);
  for (const auto& p : e->named_parameters()) EXPECT_TRUE(holds_bf16_values(p.value())) << p.key();
}

TEST(PrecisionFixture, EmulatedLogitsCloseToFp32AndNative) {
  RAGRUSS_REQUIRE_SHARED(dir, kFixture);
  auto expected = checkpoint::read_safetensors(dir / "expected.safetensors").tensors;
  LlamaForCausalLM fp32 = load_llama(dir);
  LlamaForCausalLM emu = load_llama(dir, bf16("emulated"));
  LlamaForCausalLM nat = load_llama(dir, bf16("native"));  // the fixture is tiny: native is fast
  EXPECT_EQ(emu->precision_description(), "bf16 (emulated: bf16 operands, fp32 products)");
  c10::InferenceMode guard;
  const at::Tensor ids = expected.at("input_ids");  // (1, 17)
  const at::Tensor lf = fp32->forward(ids), le = emu->forward(ids), ln = nat->forward(ids);
  const double scale = scale_of(lf);
  EXPECT_LT(max_abs_diff(lf, expected.at("logits")), 1e-4);
  EXPECT_LT(max_abs_diff(le, lf), kBf16LogitTolerance * scale);
  EXPECT_LT(max_abs_diff(ln, le), kBf16LogitTolerance * scale);
  // Measured: the same top token at all 17 positions in every pair.
  EXPECT_EQ(top1_agreement(le, lf), 1.0);
  EXPECT_EQ(top1_agreement(ln, le), 1.0);
}

TEST(PrecisionFixture, Bf16GreedyEqualsFp32WithAndWithoutCache) {
  RAGRUSS_REQUIRE_SHARED(dir, kFixture);
  auto expected = checkpoint::read_safetensors(dir / "expected.safetensors").tensors;
  const at::Tensor prompt = expected.at("input_ids"), greedy = expected.at("greedy_ids");  // fp32 greedy (HF)
  GenerateOptions o;
  o.max_new_tokens = greedy.size(1) - prompt.size(1);  // 12
  o.stop_at_eos = false;
  // Measured: emulated and native bf16 both reproduce the 12 fp32 greedy tokens exactly.
  for (const std::string matmul : {"emulated", "native"}) {
    LlamaForCausalLM m = load_llama(dir, bf16(matmul));
    for (bool cache : {true, false}) {
      o.use_cache = cache;
      EXPECT_EQ(row(generate(m, prompt, {}, o).sequences), row(greedy)) << matmul << " cache " << cache;
    }
  }
}

TEST(PrecisionFixture, Bf16CachedDecodeAgreesWithRecomputed) {
  RAGRUSS_REQUIRE_SHARED(dir, kFixture);
  auto expected = checkpoint::read_safetensors(dir / "expected.safetensors").tensors;
  const at::Tensor prompt = expected.at("input_ids"), greedy = expected.at("greedy_ids");
  LlamaForCausalLM fp32 = load_llama(dir);
  const double scale = scale_of(teacher_forced_logits(fp32, greedy, prompt.size(1), false));
  for (const std::string matmul : {"emulated", "native"}) {
    LlamaForCausalLM m = load_llama(dir, bf16(matmul));
    const at::Tensor cached = teacher_forced_logits(m, greedy, prompt.size(1), true);
    const at::Tensor recomputed = teacher_forced_logits(m, greedy, prompt.size(1), false);
    ASSERT_EQ(cached.sizes(), recomputed.sizes());
    EXPECT_LT(max_abs_diff(cached, recomputed), kBf16LogitTolerance * scale) << matmul;
    EXPECT_EQ(top1_agreement(cached, recomputed), 1.0) << matmul;
  }
}

}  // namespace
}  // namespace ragruss::llm
