#pragma once
// The VLM steps of the pipeline, each one library call that writes config.yaml first and
// manifest.json last into its output folder:
//   ragruss icl                 dataset C + retriever -> dataset C with retrieved contexts
//   ragruss pretrain-lm         the embedded default's SentencePiece vocabulary + small LLaMA
//   ragruss pretrain-projector  dataset B, LLM frozen, projector only
//   ragruss finetune            dataset C with contexts, projector + LoRA
//   ragruss eval-answers        open-loop answers on the test subjects' dataset-C windows
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "ragruss/core/config.h"
#include "ragruss/dataset/prompt.h"
#include "ragruss/llm/conversation.h"
#include "ragruss/llm/llama.h"
#include "ragruss/llm/lora.h"
#include "ragruss/llm/tokenizer.h"
#include "ragruss/vlm/trainer.h"
#include "ragruss/vlm/vlm.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::train {
class ProcessGroup;
}

namespace ragruss::vlm {

// ---- icl ----------------------------------------------------------------------------------------
inline constexpr const char* kIclFormat = "ragruss.icl_dataset";
inline constexpr int kIclFormatVersion = 1;

struct IclOptions {
  int k = 2;  // contexts stored per sample (the most any later step may use), [1, 64]
  // (ours) The k each training sample trains with, drawn uniformly from this list per sample, so one
  // fine-tuned model serves every ablation (k = 0 VLM only, 1, 2). Test samples keep k.
  std::vector<int> train_k_mix = {0, 1, 2};
  // (ours) Share of the training samples that stay in one stage s >= 2 whose previous stage is moved
  // back to s - 1, as the closed loop's own previous prediction lags behind a transition it missed:
  // the question names s - 1, the contexts are retrieved with s - 1, the answers stay the truth (s).
  // Without it ~95 % of the samples answer "the previous stage", and a model that misses one
  // transition in the closed loop never advances again. 0 = the paper's samples. Test samples keep
  // their previous stage.
  double train_previous_lag = 0.0;
  // (ours) Share of the other training samples that stay in one stage s whose previous stage is moved
  // forward to s + 1, as the closed loop's previous prediction runs ahead of a transition it took too
  // early: the question names s + 1, the contexts are retrieved with s + 1, the answers stay the truth
  // (s). Only where s + 1 has s's motion phase and next API (the carotid workflow's stages 1-2): there
  // the early answer moved the probe as s would, and the loop goes on in s; elsewhere it has turned,
  // returned or rotated the probe. Without it no sample names a previous stage after its own, and one
  // early answer is never taken back. 0 = the paper's samples. Test samples keep their previous stage.
  double train_previous_lead = 0.0;
  // (ours) The k contexts from k different subjects (rag::ContextDatabase::search_distinct_subjects):
  // each subject's best entry, not the k nearest entries, which are mostly neighbouring frames of one
  // examination. false = the paper's cosine top-k. Recorded in icl.json; `export` carries it into the
  // bundle, so `ask` and `evaluate` retrieve as the model was tuned.
  bool distinct_subjects = false;
  std::uint64_t seed = 0;  // the per-sample k, lag and lead draws
  template <class V>
  void fields(V& v) {
    v("k", k, config::between(1, 64));
    v("train_k_mix", train_k_mix);
    v("train_previous_lag", train_previous_lag, config::unit_interval());
    v("train_previous_lead", train_previous_lead, config::unit_interval());
    v("distinct_subjects", distinct_subjects);
    v("seed", seed);
  }
  void validate() const;
};

struct IclRequest {
  std::filesystem::path dataset_dir;    // c_train.jsonl, c_test.jsonl, a.h5, recipe.yaml
  std::filesystem::path retriever_dir;  // retriever.safetensors, retriever.yaml, database/
  std::filesystem::path features_file;  // the features the retriever was trained on
  std::filesystem::path out_dir;        // c_train.jsonl, c_test.jsonl with contexts, icl.json
  std::filesystem::path workflow_file;  // empty = the dataset recipe's workflow
  // (ours) Cross-fitting: train-retriever runs with holdout_folds = K, one per fold (each holds out
  // one fold of the training subjects, rag::kHoldoutFile). Each training sample's contexts are then
  // retrieved by the retriever that never saw its subject, from that retriever's database (the other
  // folds' entries), so they are as right or wrong as a test query's; test samples keep
  // retriever_dir's. The folds must hold out every training subject exactly once. Empty = every
  // sample from retriever_dir (whose training the training samples took part in).
  std::vector<std::filesystem::path> fold_retriever_dirs;
  IclOptions options;
};
struct IclSummary {
  std::int64_t train_samples = 0, test_samples = 0, database_size = 0;
  double mean_similarity = 0.0;   // of the top-1 contexts
  double top1_stage_match = 0.0;  // share of samples whose top-1 context has the sample's stage
  double train_top1_stage_match = 0.0, test_top1_stage_match = 0.0;  // the same per split
};
// Every sample's contexts: the retriever's top-k over the database's entries of the dataset's own
// training split, never from the sample's own subject. Each context keeps its similarity.
IclSummary run_icl(const IclRequest& request);

// ---- pretrain-lm --------------------------------------------------------------------------------
struct PretrainLmOptions {
  llm::TokenizerTrainOptions tokenizer;
  std::string model = "configs/models/llm_tiny.yaml";  // LlamaConfig YAML; vocab_size follows the tokenizer
  TrainOptions train;
  std::int64_t max_sequences = 4000;  // (ours) training texts drawn evenly from datasets B and C, >= 1
  std::int64_t max_tokens = 512;      // longest training sequence (longer ones are cut), >= 8
  dataset::PromptOptions prompt;
  llm::ConversationTemplate conversation;
  template <class V>
  void fields(V& v) {
    v("tokenizer", tokenizer);
    v("model", model);
    v("train", train);
    v("max_sequences", max_sequences, config::at_least(1));
    v("max_tokens", max_tokens, config::at_least(8));
    v("prompt", prompt);
    v("conversation", conversation);
  }
};
struct PretrainLmRequest {
  std::filesystem::path dataset_dir, out_dir;
  PretrainLmOptions options;
  std::int64_t stop_after_steps = -1;
};
struct PretrainLmSummary {
  std::int64_t vocab_size = 0, parameters = 0, sequences = 0;
  TrainResult train;
};
// out_dir: config.json + model.safetensors + tokenizer.model (a Hugging Face LLaMA folder),
// corpus.txt, metrics.jsonl, checkpoint/.
PretrainLmSummary run_pretrain_lm(const PretrainLmRequest& request, train::ProcessGroup& group);

// ---- pretrain-projector / finetune --------------------------------------------------------------
struct ProjectorTrainOptions {
  ProjectorOptions projector;
  TrainOptions train;
  llm::LlamaLoadOptions llm;
  dataset::PromptOptions prompt;
  llm::ConversationTemplate conversation;
  template <class V>
  void fields(V& v) {
    v("projector", projector);
    v("train", train);
    v("llm", llm);
    v("prompt", prompt);
    v("conversation", conversation);
  }
};
struct PretrainProjectorRequest {
  std::filesystem::path dataset_dir;  // b_train.jsonl, b_test.jsonl
  std::filesystem::path features_file;
  std::filesystem::path llm_dir;  // Hugging Face LLaMA folder with tokenizer.model
  std::filesystem::path out_dir;  // a model folder (vlm.h)
  ProjectorTrainOptions options;
  std::int64_t stop_after_steps = -1;
};
struct TrainSummary {
  TrainResult train;
  std::int64_t trainable_parameters = 0;
};
TrainSummary run_pretrain_projector(const PretrainProjectorRequest& request, train::ProcessGroup& group);

struct FinetuneOptions {
  llm::LoraOptions lora;  // (ours where the paper is silent: rank, alpha, dropout, targets)
  TrainOptions train;
  llm::LlamaLoadOptions llm;
  ProjectorOptions projector;  // used when no --init projector is given
  // (ours) which train.max_samples windows of c_train.jsonl fine-tuning sees: "even" (evenly spaced
  // over the file) or "stratified" (each stage in proportion to its windows, evenly spaced within
  // it, so a rare stage's count does not depend on how its short runs fall between the picks).
  std::string sampling = "even";
  // (ours) with "stratified": at least this many windows of every stage (all of a smaller stage).
  std::int64_t min_per_stage = 0;
  // (ours) keep every sample without a previous stage (the closed loop's first query, which the
  // dataset's start_windows: true adds) whatever the sampling; max_samples less those are drawn from the rest.
  bool keep_first_queries = false;
  template <class V>
  void fields(V& v) {
    v("lora", lora);
    v("train", train);
    v("llm", llm);
    v("projector", projector);
    v("sampling", sampling, config::one_of({"even", "stratified"}));
    v("min_per_stage", min_per_stage, config::at_least(0));
    v("keep_first_queries", keep_first_queries);
  }
};
struct FinetuneRequest {
  std::filesystem::path dataset_dir;  // an icl output folder (c_train.jsonl, c_test.jsonl with contexts)
  std::filesystem::path features_file;
  std::filesystem::path init_dir;  // a pretrain-projector model folder (its LLM, projector, prompt)
  std::filesystem::path llm_dir;   // instead of init_dir's LLM (optional)
  std::filesystem::path out_dir;
  FinetuneOptions options;
  std::int64_t stop_after_steps = -1;
};
TrainSummary run_finetune(const FinetuneRequest& request, train::ProcessGroup& group);
// The rows of `samples` (c_train.jsonl, named `file` in errors) that finetune trains on, in file order:
// with keep_first_queries every sample whose previous stage is none of the workflow's, then
// train.max_samples less those from the others by `sampling` and min_per_stage.
std::vector<std::int64_t> finetune_rows(const std::vector<nlohmann::ordered_json>& samples,
                                        const workflow::Workflow& wf, const FinetuneOptions& options,
                                        const std::filesystem::path& file);

// ---- eval-answers -------------------------------------------------------------------------------
struct EvalAnswersOptions {
  std::vector<int> k = {0, 1, 2};  // context counts to evaluate
  std::int64_t max_samples = 200;  // (ours) test samples answered; 0 = all
  // (ours) how max_samples are chosen: "even" (evenly spaced over the test split, so stages in
  // proportion to their windows) or "per_stage" (max_samples / stages from each stage, evenly spaced
  // within it, all of a stage that has fewer): an estimate of the macro average over stages whose
  // rare stages (Return completed is ~2 % of the windows) rest on more than one or two answers.
  std::string sampling = "even";
  std::int64_t max_new_tokens = 48;  // per answer, >= 1
  // (ours) decodings to evaluate (vlm::Decoding): "free" (greedy over the vocabulary, the paper's),
  // "constrained" (stage and API restricted to the workflow's allowed answers, vlm::workflow_choices)
  // "consistent" (constrained, explanation and API those of the answered stage) and "consistent-back"
  // (consistent, and also the stage before the previous one where the two move the probe alike); rows
  // other than free are keyed "<k>+<decoding>".
  std::vector<std::string> decodings = {"free", "constrained"};
  llm::LlamaLoadOptions llm;
  template <class V>
  void fields(V& v) {
    v("k", k);
    v("decodings", decodings);
    v("max_samples", max_samples, config::at_least(0));
    v("sampling", sampling, config::one_of({"even", "per_stage"}));
    v("max_new_tokens", max_new_tokens, config::at_least(1));
    v("llm", llm);
  }
};
struct EvalAnswersRequest {
  std::filesystem::path model_dir, dataset_dir, features_file, out_dir;
  std::filesystem::path workflow_file;  // empty = the dataset recipe's workflow
  EvalAnswersOptions options;
};
// answers.json, answers.md (per stage and average: stage, explanation and next-API accuracy, the
// share of unparsable answers, per k and decoding: result["k"]["2"], result["k"]["2+constrained"]) and
// generations.jsonl (every prompt's generated text).
nlohmann::json run_eval_answers(const EvalAnswersRequest& request);

}  // namespace ragruss::vlm
