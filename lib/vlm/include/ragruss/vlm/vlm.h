#pragma once
// The vision-language model of RAG-RUSS (DESIGN section 7): cached CLIP patch tokens -> a 2-layer
// MLP projector -> LLaMA, where every `<image>` placeholder of the Vicuna v1 prompt becomes that
// frame's projected patch tokens, in order.
//
// A model folder (what pretrain-projector and finetune write, what eval-answers and export read):
//   vlm.yaml                  VlmSpec (format ragruss.vlm v1): base LLM folder, projector options,
//                             prompt layout, conversation template, the features' encoder id
//   projector.safetensors     "0.weight" (H, Dv), "0.bias", "2.weight" (D, H), "2.bias" (LLaVA's
//                             mm_projector indices without the "model.mm_projector." prefix)
//   adapter/                  LoRA in the PEFT layout (finetune only)
#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "ragruss/core/config.h"
#include "ragruss/dataset/prompt.h"
#include "ragruss/llm/conversation.h"
#include "ragruss/llm/llama.h"
#include "ragruss/llm/lora.h"
#include "ragruss/llm/tokenizer.h"

namespace ragruss::vlm {

inline constexpr const char* kVlmFormat = "ragruss.vlm";
inline constexpr int kVlmFormatVersion = 1;
inline constexpr const char* kVlmSpecFile = "vlm.yaml";
inline constexpr const char* kProjectorFile = "projector.safetensors";
inline constexpr const char* kAdapterDir = "adapter";
inline constexpr const char* kTokenizerFile = "tokenizer.model";  // inside an LLM folder

struct ProjectorOptions {
  int input_dim = 0;   // vision width Dv (768 for ViT-B/32); 0 = taken from the features
  int hidden_dim = 0;  // first layer's width; 0 = output_dim (LLaVA: the LLM width)
  int output_dim = 0;  // LLM width D (4096 for Vicuna-7B); 0 = taken from the LLM
  // paper: z = GELU(W2 GELU(W1 x)) as the paper writes it; mlp2x_gelu: LLaVA's W2 GELU(W1 x).
  std::string type = "paper";
  // (ours) visual tokens per frame: 0 = every patch token (the paper's, 49 for ViT-B/32 at 224);
  // n > 0 = the patch grid average-pooled to n x n tokens before the projector (adaptive pooling,
  // as torch's adaptive_avg_pool2d), which shortens a prompt with contexts for small CPU budgets.
  int pool = 0;
  template <class V>
  void fields(V& v) {
    v("input_dim", input_dim, config::at_least(0));
    v("hidden_dim", hidden_dim, config::at_least(0));
    v("output_dim", output_dim, config::at_least(0));
    v("type", type, config::one_of({"paper", "mlp2x_gelu"}));
    v("pool", pool, config::between(0, 64));
  }
};

class ProjectorImpl : public torch::nn::Module {
 public:
  // input_dim and output_dim must be resolved (> 0).
  explicit ProjectorImpl(const ProjectorOptions& options);
  at::Tensor forward(const at::Tensor& x);  // (..., Dv) float32 -> (..., D) float32
  const ProjectorOptions& options() const { return options_; }
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};  // registered as "0" and "2"

 private:
  ProjectorOptions options_;
};
TORCH_MODULE(Projector);

// vlm.yaml.
struct VlmSpec {
  std::string format = kVlmFormat;
  int format_version = kVlmFormatVersion;
  std::string llm;         // base LLM folder (Hugging Face LLaMA + tokenizer.model); relative = to vlm.yaml's folder
  std::string adapter;     // LoRA folder relative to the model folder, "" = none
  std::string encoder_id;  // fingerprint of the encoder whose features the projector takes
  int patches = 0;         // patch tokens per frame
  ProjectorOptions projector;
  dataset::PromptOptions prompt;
  llm::ConversationTemplate conversation;
  template <class V>
  void fields(V& v) {
    v("format", format, config::one_of({kVlmFormat}));
    v("format_version", format_version, config::between(kVlmFormatVersion, kVlmFormatVersion));
    v("llm", llm);
    v("adapter", adapter);
    v("encoder_id", encoder_id);
    v("patches", patches, config::at_least(0));
    v("projector", projector);
    v("prompt", prompt);
    v("conversation", conversation);
  }
};

// The model in memory.
struct VlmModel {
  VlmSpec spec;
  std::filesystem::path llm_dir;  // resolved
  llm::LlamaForCausalLM llm{nullptr};
  Projector projector{nullptr};
  std::shared_ptr<llm::Tokenizer> tokenizer;

  // (N, P, Dv) float32 patch tokens -> (N, P', D) in the LLM's dtype and device; P' = P, or
  // pool * pool with projector.pool (P must then be a square grid of at least pool x pool).
  at::Tensor project(const at::Tensor& patches);
  // Token ids + labels of a conversation (llm::tokenize_conversation with the spec's template).
  llm::TokenizedConversation tokenize(const nlohmann::ordered_json& conversations) const;
  // The embedded sequence with the projected frames spliced at the image slots. patches (N_img, P, Dv).
  llm::SplicedSequence splice(const llm::TokenizedConversation& conversation, const at::Tensor& patches);
  // The same with the frames already projected: visual (N_img, P', D) as project returns.
  llm::SplicedSequence splice_projected(const llm::TokenizedConversation& conversation, const at::Tensor& visual);
};

// Loads an LLM folder (config.json, weights, tokenizer.model) and checks that the tokenizer fits the
// model's vocabulary.
void load_llm_folder(const std::filesystem::path& dir, const llm::LlamaLoadOptions& options, VlmModel& into);
// Loads a model folder: vlm.yaml, its base LLM, the projector and, when named, the adapter.
VlmModel load_vlm(const std::filesystem::path& dir, const llm::LlamaLoadOptions& options = {});
// Writes vlm.yaml and projector.safetensors (and the adapter when `lora` is given) into `dir`.
void save_vlm(const std::filesystem::path& dir, VlmModel& model, const llm::LoraOptions* lora);

// Every string the answers must reproduce (stage names, explanations, API names) encodes without
// unknown pieces and decodes back to itself; throws Error naming the string and `tokenizer_name`.
void check_tokenizer_covers(const llm::Tokenizer& tokenizer, const std::vector<std::string>& strings,
                            const std::string& tokenizer_name);

// JSON turns [{from, value}] -> llm messages.
std::vector<llm::Message> to_messages(const nlohmann::ordered_json& conversations);

}  // namespace ragruss::vlm
