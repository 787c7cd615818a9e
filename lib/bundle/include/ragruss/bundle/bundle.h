#pragma once
// The deployable bundle (DESIGN section 8): one self-contained folder that `ragruss ask`,
// `ask --serve` and `ragruss evaluate --bundle` load, verified before anything in it is used.
//
//   bundle.json              format ragruss.bundle v2, toolkit version and git hash, the resolved
//                            configs, SHA-256 and size of every other file, how the LLM is packaged,
//                            and bundle_sha256 over its own content (a changed, missing or extra
//                            file, or another format version, is one clear error)
//   workflow.yaml            the examination
//   ask.yaml                 AskSpec: the questions, the encoder options the features used
//   encoder/                 the frozen CLIP vision tower (Hugging Face folder)
//   retriever/               retriever.safetensors, retriever.yaml
//   database/                contexts.h5 (the training split's entries: embeddings (N, E) float32, id,
//                            subject, frames, stages, the answers as JSON; lib/bundle/src/contexts.h),
//                            context_patches.h5 (frame_id (F) int64, patches (F, P, D) float32); h5py reads both
//   vlm/                     vlm.yaml, projector.safetensors, mm_projector.bin (LLaVA's
//                            "model.mm_projector.*" names, torch.load reads it)
//   llm/                     the LLaMA with LoRA merged (Hugging Face folder + tokenizer.model),
//                            when packaged "merged"
//   vlm/adapter/             packaged "adapter": the LoRA in the PEFT layout (adapter_config.json,
//                            adapter_model.safetensors); the base LLM folder stays where it is,
//                            named in vlm.yaml and bundle.json by absolute path with the size and
//                            SHA-256 of each file the loader reads, and is merged with the adapter at load
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "ragruss/bundle/request.h"
#include "ragruss/core/config.h"
#include "ragruss/llm/llama.h"
#include "ragruss/vision/vision_config.h"

namespace ragruss::workflow {
class Workflow;
}

namespace ragruss::bundle {

inline constexpr const char* kBundleFormat = "ragruss.bundle";
inline constexpr int kBundleFormatVersion = 2;
inline constexpr const char* kManifestFile = "bundle.json";

// What `ask` needs besides the models: the dataset-C question phrasings the model was tuned on.
struct AskSpec {
  std::string stage_question;  // "{previous_stage}" is replaced by the previous stage's name
  std::string explanation_question;
  std::string api_question;
  std::string no_previous_stage = "No previous stage";
  int window_frames = 5;           // I_{t-D} is window_frames - 1 steps back
  bool distinct_subjects = false;  // contexts from k different subjects, as icl retrieved them (icl.json)
  vision::EncoderOptions encoder;  // as the features were encoded
  template <class V>
  void fields(V& v) {
    v("stage_question", stage_question);
    v("explanation_question", explanation_question);
    v("api_question", api_question);
    v("no_previous_stage", no_previous_stage);
    v("window_frames", window_frames, config::at_least(2));
    v("distinct_subjects", distinct_subjects);
    v("encoder", encoder);
  }
};

struct ExportOptions {
  // How the bundle carries the language model: "merged" (LoRA merged, the whole LLM copied into
  // llm/) or "adapter" (the PEFT adapter copied, the base LLM referenced by path + hashes: for 7B
  // bases, whose 13 GB need not be copied per bundle; every load re-hashes the base's files).
  std::string llm = "merged";
  template <class V>
  void fields(V& v) {
    v("llm", llm, config::one_of({"merged", "adapter"}));
  }
};

struct ExportRequest {
  std::filesystem::path encoder_dir;  // the vision tower the features came from
  std::filesystem::path
      features_file;  // the dataset's features.h5 (its config.yaml beside it gives the encoder options)
  std::filesystem::path retriever_dir;  // train-retriever output
  std::filesystem::path model_dir;      // finetune output
  std::filesystem::path dataset_dir;    // the dataset (or icl) folder: c_train.jsonl and its recipe
  std::filesystem::path out_dir;
  ExportOptions options;
};
struct ExportSummary {
  std::int64_t files = 0, bytes = 0, contexts = 0;
};
// Writes the bundle into a temporary folder (<out_dir>.partial) and renames it to out_dir when
// complete. bundle.json, written last, is the step's manifest (the resolved configs, sources and
// file hashes); the bundle holds no manifest.json or config.yaml of its own.
ExportSummary run_export(const ExportRequest& request);

// Checks bundle.json's format and version, that bundle.json is as export wrote it (bundle_sha256),
// every file's size and SHA-256, that no file exists that it does not list and, for an "adapter"
// bundle, the size and SHA-256 of each referenced base LLM file; throws one Error naming the bundle
// and the file. Returns bundle.json.
nlohmann::json verify_bundle(const std::filesystem::path& dir);

struct Answer {
  int stage = 0;                   // 1-based, 0 = not a workflow stage
  int api = -1;                    // index into the workflow's APIs, -1 = invalid
  std::vector<std::string> texts;  // generated answers (stage, explanation, next API); empty in rag-only
  nlohmann::json contexts = nlohmann::json::array();  // [{id, subject, stage, similarity}]
  double encode_ms = 0, retrieve_ms = 0, project_ms = 0, prefill_ms = 0, decode_ms = 0;
  std::int64_t prompt_tokens = 0, reused_tokens = 0;  // positions prefilled; of those, from the prefix cache
  std::int64_t cached_frames = 0;                     // context frames whose projected tokens came from the frame cache
  nlohmann::json to_json(const workflow::Workflow& wf) const;
  // {"contexts", "timing_ms", "prompt_tokens", "reused_tokens", "cached_frames"}: what to_json and the
  // closed loop's steps.jsonl report of the query's work.
  nlohmann::json work_json() const;
};

struct AskOptions {
  int k = 2;  // contexts, [0, 16]
  std::int64_t max_new_tokens = 48;
  llm::LlamaLoadOptions llm;
  template <class V>
  void fields(V& v) {
    v("k", k, config::between(0, 16));
    v("max_new_tokens", max_new_tokens, config::at_least(1));
    v("llm", llm);
  }
};

// A loaded, verified bundle. ask() is safe to call from several threads at once.
class Assistant {
 public:
  // verify_bundle first. An "adapter" bundle's base is loaded in fp32 and the adapter merged into
  // it, then the model is set to options' precision: the same weights a "merged" export holds.
  static Assistant load(const std::filesystem::path& dir, const llm::LlamaLoadOptions& options = {});
  Assistant(Assistant&&) noexcept;
  ~Assistant();
  // current / previous: (rows, cols) uint8 B-mode images; previous_stage 0 = none. Throws Error for
  // images of another size or depth and stages outside the workflow. `decoding`: free, or the stage
  // and API answers over the workflow's allowed answers only (constrained), and then the answered
  // stage's explanation and API (consistent); see vlm/decoding.h.
  Answer ask(const at::Tensor& current, const at::Tensor& previous, int previous_stage, int k, Mode mode,
             std::int64_t max_new_tokens = 48, vlm::Decoding decoding = vlm::Decoding::free) const;
  // The KV cache of the prompt's fixed beginning (system prompt, task, context header), computed by
  // the first query and reused by the later ones (on by default; off for the latency ablation).
  void set_prefix_cache(bool enabled);
  // The contexts' projected patch tokens kept by frame id (vlm::ProjectedFrameCache), so a frame
  // retrieved again is not projected again (on by default; off for the latency ablation). Either
  // way the cache starts empty; the answers are the same bits with and without it.
  void set_frame_cache(bool enabled);
  const workflow::Workflow& workflow() const;
  const nlohmann::json& manifest() const;
  int image_rows() const;
  int image_cols() const;
  int window_frames() const;  // the dataset window the model was trained on (ask.yaml)

 private:
  struct Impl;
  explicit Assistant(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace ragruss::bundle
