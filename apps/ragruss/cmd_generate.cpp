// `ragruss generate`: greedy (or sampled) continuation of token ids with a Hugging Face LLaMA folder,
// for inspecting a model; optionally dumps the prompt's logits.
#include <ATen/ATen.h>

#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "cli.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/llm/generate.h"
#include "ragruss/llm/llama.h"

namespace {

namespace fs = std::filesystem;

struct GenerateArgs {
  std::string model;
  std::string ids;
  std::int64_t max_new_tokens = 16;
  bool no_cache = false;
  std::string dump_logits;
  std::string precision = "fp32";
  std::string bf16_matmul = "auto";
  double temperature = 0.0;
  double top_p = 1.0;
};

void setup(ragruss::app::Command& cmd) {
  static GenerateArgs args;
  cmd.app->add_option("--model", args.model, "Hugging Face LLaMA folder (config.json + safetensors or .bin)")
      ->required();
  cmd.app->add_option("--ids", args.ids, "prompt token ids, comma-separated (BOS included if wanted)")->required();
  cmd.app->add_option("--max-new-tokens", args.max_new_tokens, "tokens to generate")->capture_default_str();
  cmd.app->add_flag("--no-cache", args.no_cache, "recompute the whole sequence every step (verifies the KV cache)");
  cmd.app->add_option("--dump-logits", args.dump_logits,
                      "write the prompt's logits (1, T, V) float32 as tensor `logits`");
  auto* precision_opt = cmd.app->add_option("--precision", args.precision, "fp32 or bf16")
                            ->capture_default_str()
                            ->check(CLI::IsMember({"fp32", "bf16"}));
  auto* matmul_opt =
      cmd.app
          ->add_option("--bf16-matmul", args.bf16_matmul,
                       "bf16 matrix products: native (libtorch bf16 kernels), emulated (bf16 values, fp32 GEMM) or "
                       "auto (native where the CPU/device has fast bf16 kernels)")
          ->capture_default_str()
          ->check(CLI::IsMember({"auto", "native", "emulated"}));
  cmd.app->add_option("--temperature", args.temperature, "0 = greedy")->capture_default_str();
  cmd.app->add_option("--top-p", args.top_p, "nucleus sampling mass")->capture_default_str();
  cmd.add_seed(0);
  cmd.run = [&cmd, precision_opt, matmul_opt] {
    RAGRUSS_CHECK(args.max_new_tokens >= 0, "--max-new-tokens " << args.max_new_tokens << " must be >= 0");
    if (!args.dump_logits.empty())
      RAGRUSS_CHECK(fs::path(args.dump_logits).extension() == ".safetensors",
                    "--dump-logits " << args.dump_logits << ": the file name must end in .safetensors");
    // --config/--set give LlamaLoadOptions (precision, bf16_matmul, device); flags win.
    ragruss::llm::LlamaLoadOptions load = cmd.options<ragruss::llm::LlamaLoadOptions>();
    if (precision_opt->count() > 0) load.precision = args.precision;
    if (matmul_opt->count() > 0) load.bf16_matmul = args.bf16_matmul;
    ragruss::llm::LlamaForCausalLM model = ragruss::llm::load_llama(args.model, load);
    RAGRUSS_LOG(info, "generate: " << args.model << ", " << model->precision_description());
    const auto ids = ragruss::with_context("--ids", [&] { return ragruss::llm::parse_token_ids(args.ids); });
    at::Tensor prompt = at::tensor(ids, at::kLong).view({1, -1});
    ragruss::llm::GenerateOptions options;
    options.max_new_tokens = args.max_new_tokens;
    options.use_cache = !args.no_cache;
    options.temperature = args.temperature;
    options.top_p = args.top_p;
    options.seed = cmd.common.seed;
    options.keep_prompt_logits = !args.dump_logits.empty();
    const ragruss::llm::GenerateResult result = ragruss::llm::generate(model, prompt, {}, options);
    std::cout << "generated:";
    for (auto id : result.new_tokens[0]) std::cout << ' ' << id;
    std::cout << "\n";
    if (!args.dump_logits.empty()) {
      const fs::path out(args.dump_logits);
      ragruss::llm::write_prompt_logits(out, result.prompt_logits, args.model);
      std::cout << "logits: " << out.string() << "\n";
    }
  };
}

const ragruss::app::Registration reg{"generate", "continue token ids with a LLaMA folder (inspection)", setup, 910};

}  // namespace
