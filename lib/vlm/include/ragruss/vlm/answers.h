#pragma once
// Answers from the model: greedy multi-turn generation with the KV cache (each human turn is
// answered before the next is appended, as a robot would ask), and parsing of the answer texts
// into workflow stages and APIs.
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace ragruss::workflow {
class Workflow;
}

namespace ragruss::vlm {

struct VlmModel;

// Trimmed, one trailing '.' dropped: the form answers are compared in.
std::string normalize_answer(const std::string& text);
// 1-based stage whose name equals the normalised text exactly, 0 = none (an invalid answer).
int parse_stage(const std::string& text, const workflow::Workflow& wf);
// Index into wf.apis() of the API named by the normalised text, -1 = none.
int parse_api(const std::string& text, const workflow::Workflow& wf);

struct GeneratedTurns {
  std::vector<std::string> texts;                 // one per human turn
  std::vector<std::vector<std::int64_t>> tokens;  // generated ids per turn (EOS excluded)
  std::int64_t prompt_tokens = 0;                 // positions of the first prefill (visual tokens included)
  double prefill_ms = 0.0, decode_ms = 0.0;
};

// Answers every human turn of `conversations` ([{from, value}], gpt values ignored) in order.
// Images (placeholders) may appear in the first turn only; patches (N_img, P, Dv) float32.
GeneratedTurns generate_turns(VlmModel& model, const nlohmann::ordered_json& conversations, const at::Tensor& patches,
                              std::int64_t max_new_tokens);

}  // namespace ragruss::vlm
