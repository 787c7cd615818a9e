#pragma once
// Answers from the model: greedy multi-turn generation with the KV cache (each human turn is
// answered before the next is appended, as a robot would ask), and parsing of the answer texts
// into workflow stages and APIs.
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <list>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <unordered_map>
#include <vector>

#include "ragruss/vlm/decoding.h"

namespace ragruss::workflow {
class Workflow;
}

namespace ragruss::llm {
class KvCache;
}

namespace ragruss::vlm {

struct VlmModel;

// The keys and values of a prompt's fixed beginning (the system prompt, the task and the context
// header: the text before the first image), computed once and reused by every later prompt whose
// tokens start the same way. Thread-safe; the first prompt that runs fills it.
class PrefixCache {
 public:
  // Restores the longest common prefix of `ids` and the stored prefix, at most `limit` positions,
  // into the empty `cache`; returns how many positions it restored (0 when nothing is stored).
  std::int64_t restore(const std::vector<std::int64_t>& ids, std::int64_t limit, llm::KvCache& cache) const;
  // Stores the first `length` positions of `cache` as the prefix for `ids` (no-op once filled).
  void store(const std::vector<std::int64_t>& ids, std::int64_t length, const llm::KvCache& cache);
  bool empty() const;
  std::int64_t length() const;

 private:
  mutable std::mutex mutex_;
  std::vector<std::int64_t> ids_;
  std::vector<at::Tensor> k_, v_;  // per layer (1, Hkv, L, Dh)
};

// Projected patch tokens of database frames by frame id (what a context contributes to every prompt
// that retrieves it), so a frame retrieved again is not projected again. Least recently used frames
// leave once `capacity` frames are held; capacity 0 = nothing is kept. Query frames (id < 0) are
// never kept: they change every query. Thread-safe.
class ProjectedFrameCache {
 public:
  explicit ProjectedFrameCache(std::size_t capacity = 4096) : capacity_(capacity) {}
  // (N, P', D) visual tokens for frames `ids` whose patch tokens are `patches` (N, P, Dv): the rows
  // of frames already held come from the cache, the others are projected (in one batch) and kept.
  // `hits`, when given, receives how many rows came from the cache.
  at::Tensor project(VlmModel& model, const std::vector<std::int64_t>& ids, const at::Tensor& patches,
                     std::int64_t* hits = nullptr);
  void clear();
  std::size_t size() const;
  std::uint64_t hits() const;
  std::uint64_t misses() const;

 private:
  mutable std::mutex mutex_;
  std::size_t capacity_;
  std::list<std::int64_t> order_;  // most recently used first
  std::unordered_map<std::int64_t, std::pair<at::Tensor, std::list<std::int64_t>::iterator>> held_;
  std::uint64_t hits_ = 0, misses_ = 0;
};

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
  std::int64_t reused_tokens = 0;                 // of those, taken from the prefix cache
  double prefill_ms = 0.0, decode_ms = 0.0;
};

// The answers one turn may take. Decoding is restricted at every step to the tokens that continue
// one of them (a prefix trie over their ids, each closed by EOS), so the turn ends on exactly one of
// them: constrained decoding over the vocabulary, greedy within the allowed tokens. Empty = free.
using TurnChoices = std::vector<std::string>;

// Workflow-constrained answers: turn 0 (stage) the stages the workflow's order allows after
// `previous_stage` (the same stage or the next one; every stage when there is none, 0; with
// `same_motion_back` also the one before where wf.same_motion_as_next(previous_stage - 1)); turn 1
// (explanation) free; turn 2 (next API) the workflow's APIs.
std::vector<TurnChoices> workflow_choices(const workflow::Workflow& wf, int previous_stage,
                                          bool same_motion_back = false);

// Answers every human turn of `conversations` ([{from, value}], gpt values ignored) in order.
// Images (placeholders) may appear in the first turn only; patches (N_img, P, Dv) float32.
// With `prefix`, the text before the first image is taken from (or put into) the prefix cache.
// With `choices`, turn q is restricted to (*choices)[q] where that is present and not empty. With
// `consistent_with`, a first answer naming one of its stages restricts turns 1 and 2 (dataset C's
// explanation and next-API questions) to that stage's explanation and next API.
GeneratedTurns generate_turns(VlmModel& model, const nlohmann::ordered_json& conversations, const at::Tensor& patches,
                              std::int64_t max_new_tokens, PrefixCache* prefix = nullptr,
                              const std::vector<TurnChoices>* choices = nullptr,
                              const workflow::Workflow* consistent_with = nullptr);
// The same with the frames already projected: visual (N_img, P', D) as VlmModel::project returns.
GeneratedTurns generate_turns_projected(VlmModel& model, const nlohmann::ordered_json& conversations,
                                        const at::Tensor& visual, std::int64_t max_new_tokens,
                                        PrefixCache* prefix = nullptr,
                                        const std::vector<TurnChoices>* choices = nullptr,
                                        const workflow::Workflow* consistent_with = nullptr);
// What `decoding` restricts after `previous_stage` (0 = none), as generate_turns takes it: the
// turns' choices (none for free decoding) and the workflow the later answers follow (consistent).
struct DecodingChoices {
  std::vector<TurnChoices> turns;
  const workflow::Workflow* consistent_with = nullptr;
  const std::vector<TurnChoices>* choices() const { return turns.empty() ? nullptr : &turns; }
};
DecodingChoices decoding_choices(const workflow::Workflow& wf, Decoding decoding, int previous_stage);
// generate_turns_projected with the choices `decoding` asks for after `previous_stage` (0 = none).
GeneratedTurns generate_answers(VlmModel& model, const workflow::Workflow& wf,
                                const nlohmann::ordered_json& conversations, const at::Tensor& visual,
                                std::int64_t max_new_tokens, PrefixCache* prefix, Decoding decoding,
                                int previous_stage);

}  // namespace ragruss::vlm
