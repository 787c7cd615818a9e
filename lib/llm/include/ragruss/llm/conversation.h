#pragma once
// The Vicuna v1 conversation template exactly as LLaVA's `conv_vicuna_v1` (SeparatorStyle.TWO), and
// token ids + labels built segment by segment for instruction tuning.
//
// Rendered prompt (LLaVA get_prompt):
//   system + " " + "USER: " + q1 + " " + "ASSISTANT: " + a1 + "</s>" + "USER: " + q2 + " " + "ASSISTANT:"
// (a message with empty text renders as "ROLE:" with no separator: the generation prompt).
//
// Tokenisation, segment by segment; no substring is ever re-tokenised:
//  - ids start with BOS once.
//  - The text between boundaries is one segment, encoded whole. Boundaries: an image slot, the start
//    of an assistant answer, and the "</s>" after it.
//  - A context segment at the start of the prompt or right after an image slot is encoded with the
//    dummy "▁" prefix (Tokenizer::encode_plain), as LLaVA's tokenizer_image_token encodes each chunk;
//    one right after "</s>" is encoded without it (Tokenizer::encode_continuation), as the HF
//    tokenizer (legacy: false) encodes the text after a special token.
//  - The context segment ends with "ASSISTANT:"; the answer is encoded with encode_plain(answer): its
//    dummy "▁" is the space of ": ". SentencePiece splits pieces at whitespace (no LLaMA piece holds an
//    inner "▁"), so these ids equal those of the whole rendered string.
//  - "</s>" after an answer is the EOS id, never text.
//  - Labels: the answer ids and their EOS carry their own id; everything else (BOS, system, user
//    turns, role names, image slots) is kIgnoreIndex (-100).
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "ragruss/core/config.h"
#include "ragruss/llm/tokenizer.h"

namespace ragruss::llm {

inline constexpr std::int64_t kImageTokenIndex = -200;  // image slot marker in input_ids (LLaVA IMAGE_TOKEN_INDEX)

struct ConversationTemplate {
  std::string system =
      "A chat between a curious user and an artificial intelligence assistant. The assistant gives helpful, "
      "detailed, and polite answers to the user's questions.";
  std::string user_role = "USER";
  std::string assistant_role = "ASSISTANT";
  std::string sep = " ";      // after the system prompt and each user turn
  std::string sep2 = "</s>";  // after each assistant answer (tokenised as the EOS id)
  std::string image_placeholder = "<image>";
  template <class V>
  void fields(V& v) {
    v("system", system);
    v("user_role", user_role);
    v("assistant_role", assistant_role);
    v("sep", sep);
    v("sep2", sep2);
    v("image_placeholder", image_placeholder);
  }
};

// One turn as LLaVA JSON stores it: from "human" or "gpt".
struct Message {
  std::string from;
  std::string value;
};

// The prompt string; turns must alternate human, gpt, human, ... (an empty last gpt value renders
// the generation prompt "ASSISTANT:").
std::string render_prompt(const std::vector<Message>& messages, const ConversationTemplate& tmpl = {});

struct Segment {
  enum class Kind { bos, context, image, answer, eos };
  Kind kind;
  std::string text;          // the text encoded (empty for bos, image, eos)
  bool dummy_prefix = true;  // context/answer: encoded with encode_plain (true) or encode_continuation
  std::int64_t begin = 0;    // [begin, end) in input_ids
  std::int64_t end = 0;
};

struct TokenizedConversation {
  std::vector<std::int64_t> input_ids;        // BOS, text ids, kImageTokenIndex at image slots
  std::vector<std::int64_t> labels;           // same length; kIgnoreIndex except answers and their EOS
  std::vector<std::int64_t> image_positions;  // index of each image slot in input_ids, in order
  std::vector<Segment> segments;
};

TokenizedConversation tokenize_conversation(const Tokenizer& tokenizer, const std::vector<Message>& messages,
                                            const ConversationTemplate& tmpl = {});

// Token ids and labels with the visual tokens spliced in.
struct SplicedSequence {
  at::Tensor embeds;  // (T', D) in the embedding dtype, T' = T + N_img * (P - 1)
  at::Tensor labels;  // (T') int64; kIgnoreIndex at every visual position
};
// image_features (N_img, P, D): slot k of `conversation` becomes the P rows of image k. `embed` maps
// (1, T) int64 ids to (1, T, D) embeddings (the model's embed()). Slot and image counts must agree.
SplicedSequence splice_image_embeddings(const TokenizedConversation& conversation, const at::Tensor& image_features,
                                        const std::function<at::Tensor(const at::Tensor&)>& embed);

struct PaddedBatch {
  at::Tensor embeds;          // (B, T, D), zeros at padding
  at::Tensor attention_mask;  // (B, T) int64, 1 = real
  at::Tensor labels;          // (B, T) int64, kIgnoreIndex at padding
};
// Right padding for training, left padding for generation.
PaddedBatch pad_batch(const std::vector<SplicedSequence>& sequences, bool left_padding);

}  // namespace ragruss::llm
