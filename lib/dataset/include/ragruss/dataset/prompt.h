#pragma once
// How a dataset-C sample becomes the prompt the model reads (the paper's Figure 4 layout), in one
// place for training, evaluation, `ask` and the LLaVA export:
//
//   human: <task: the workflow's stages and APIs>
//          <context header>
//          Example 1: <image> <image> Previous stage: P. Stage: S. Explanation: E. Next API: A.
//          ... (k retrieved contexts, their answers as prompt text, never as loss targets)
//          <query header> <image> <image> <the sample's stage question>
//   gpt:   <stage>
//   human: <explanation question>      gpt: <explanation>
//   human: <next-API question>         gpt: <next API>
//
// Images are listed in the order of their placeholders: each context's two frames, then the query's.
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "ragruss/core/config.h"

namespace ragruss::workflow {
class Workflow;
}

namespace ragruss::dataset {

struct PromptOptions {
  // "{stages}" becomes "1 <stage>, 2 <stage>, ..." and "{apis}" the API names, from the workflow.
  std::string task =
      "You guide a robotic carotid ultrasound examination. Its stages, in order: {stages}. The probe "
      "motions (APIs): {apis}. Answer with the exact stage and API names.";
  std::string context_header = "Similar scanning contexts retrieved from expert demonstrations:";
  // One retrieved context; {n} counts from 1. Must hold exactly two image placeholders.
  std::string context =
      "Example {n}: <image>\n<image>\nPrevious stage: {previous_stage}. Stage: {stage}. Explanation: "
      "{explanation}. Next API: {next_api}.";
  std::string query_header = "Current scan:";
  std::string image_placeholder = "<image>";
  template <class V>
  void fields(V& v) {
    v("task", task);
    v("context_header", context_header);
    v("context", context);
    v("query_header", query_header);
    v("image_placeholder", image_placeholder);
  }
  // Two placeholders in `context`, none in the other texts. Throws Error naming the key.
  void validate() const;
};

// `text` with every occurrence of `from` replaced by `to` (left to right, replacements not rescanned;
// an empty `from` leaves the text as is): how the prompt templates' {placeholders} are filled.
std::string replace_all(std::string text, const std::string& from, const std::string& to);

// The task text with the workflow's stages and APIs filled in.
std::string task_description(const workflow::Workflow& wf, const PromptOptions& options);

struct Prompt {
  nlohmann::ordered_json conversations = nlohmann::ordered_json::array();  // [{from, value}], human first
  std::vector<std::string> images;                                         // image file names, placeholder order
  std::vector<std::int64_t> frames;                                        // frame store ids, placeholder order
};

// The prompt of a dataset-C sample with its first `k` contexts (k <= contexts present, else an Error
// naming the sample). `task` is task_description(); empty leaves it out.
Prompt build_prompt(const nlohmann::ordered_json& sample, int k, const std::string& task, const PromptOptions& options);

// The contexts a sample trains with: its "k" (drawn by `ragruss icl` from the configured mix), or all
// of them when it has none.
int sample_k(const nlohmann::ordered_json& sample);

// One dataset-C context as `ragruss icl` stores it (validate_sample checks this shape).
nlohmann::ordered_json make_context(const nlohmann::ordered_json& context_sample, double similarity);

}  // namespace ragruss::dataset
