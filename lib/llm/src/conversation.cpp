#include "ragruss/llm/conversation.h"

#include <torch/torch.h>

#include "ragruss/core/error.h"
#include "ragruss/llm/llama.h"

namespace ragruss::llm {

namespace {

void check_turns(const std::vector<Message>& messages) {
  RAGRUSS_CHECK(!messages.empty(), "conversation: no messages");
  for (std::size_t i = 0; i < messages.size(); ++i) {
    const char* expected = i % 2 == 0 ? "human" : "gpt";
    RAGRUSS_CHECK(messages[i].from == expected, "conversation: turn " << i << " is from \"" << messages[i].from
                                                                      << "\", expected \"" << expected
                                                                      << "\" (turns alternate human, gpt)");
  }
}

}  // namespace

std::string render_prompt(const std::vector<Message>& messages, const ConversationTemplate& t) {
  check_turns(messages);
  std::string ret = t.system + t.sep;
  for (std::size_t i = 0; i < messages.size(); ++i) {
    const std::string& role = i % 2 == 0 ? t.user_role : t.assistant_role;
    if (!messages[i].value.empty()) {
      ret += role + ": " + messages[i].value + (i % 2 == 0 ? t.sep : t.sep2);
    } else {
      ret += role + ":";
    }
  }
  return ret;
}

TokenizedConversation tokenize_conversation(const Tokenizer& tok, const std::vector<Message>& messages,
                                            const ConversationTemplate& t) {
  check_turns(messages);
  TokenizedConversation out;
  auto add = [&](Segment::Kind kind, std::string text, bool dummy_prefix, const std::vector<std::int64_t>& ids,
                 bool labelled) {
    Segment s{kind, std::move(text), dummy_prefix, static_cast<std::int64_t>(out.input_ids.size()), 0};
    for (auto id : ids) {
      out.input_ids.push_back(id);
      out.labels.push_back(labelled ? id : kIgnoreIndex);
    }
    s.end = static_cast<std::int64_t>(out.input_ids.size());
    out.segments.push_back(std::move(s));
  };
  add(Segment::Kind::bos, "", false, {tok.bos_id()}, false);

  std::string context = t.system + t.sep;
  bool after_special = false;  // the pending context follows "</s>"
  auto flush = [&] {
    if (context.empty()) return;
    const bool prefix = !after_special;
    add(Segment::Kind::context, context, prefix, prefix ? tok.encode_plain(context) : tok.encode_continuation(context),
        false);
    context.clear();
    after_special = false;
  };

  for (std::size_t i = 0; i < messages.size(); ++i) {
    const std::string& value = messages[i].value;
    if (i % 2 == 0) {
      if (value.empty()) {
        context += t.user_role + ":";
        continue;
      }
      context += t.user_role + ": ";
      std::size_t pos = 0;
      while (true) {
        const std::size_t hit = t.image_placeholder.empty() ? std::string::npos : value.find(t.image_placeholder, pos);
        if (hit == std::string::npos) {
          context += value.substr(pos);
          break;
        }
        context += value.substr(pos, hit - pos);
        flush();
        out.image_positions.push_back(static_cast<std::int64_t>(out.input_ids.size()));
        add(Segment::Kind::image, "", false, {kImageTokenIndex}, false);
        after_special = false;  // LLaVA encodes the chunk after an image as a fresh string
        pos = hit + t.image_placeholder.size();
      }
      context += t.sep;
    } else {
      RAGRUSS_CHECK(value.find(t.image_placeholder) == std::string::npos || t.image_placeholder.empty(),
                    "conversation: turn " << i << " (gpt) contains an image placeholder");
      if (value.empty()) {
        context += t.assistant_role + ":";
        continue;
      }
      context += t.assistant_role + ":";
      flush();
      add(Segment::Kind::answer, value, true, tok.encode_plain(value), true);
      RAGRUSS_CHECK(t.sep2 == "</s>", "conversation: sep2 \"" << t.sep2 << "\" is not supported (the EOS token </s>)");
      add(Segment::Kind::eos, "", false, {tok.eos_id()}, true);
      after_special = true;
    }
  }
  flush();
  return out;
}

SplicedSequence splice_image_embeddings(const TokenizedConversation& conv, const at::Tensor& image_features,
                                        const std::function<at::Tensor(const at::Tensor&)>& embed) {
  const auto n_slots = static_cast<std::int64_t>(conv.image_positions.size());
  if (n_slots > 0 || image_features.defined()) {
    RAGRUSS_CHECK(image_features.defined() && image_features.dim() == 3,
                  "image features must be (N_img, P, D) for " << n_slots << " image slots");
    RAGRUSS_CHECK(image_features.size(0) == n_slots, "the conversation has " << n_slots << " image slots but "
                                                                             << image_features.size(0)
                                                                             << " images were given");
  }
  const auto t = static_cast<std::int64_t>(conv.input_ids.size());
  at::Tensor ids = torch::tensor(conv.input_ids, at::kLong);
  at::Tensor is_image = ids == kImageTokenIndex;
  // Embed all text at once (slots temporarily id 0), then cut around the slots.
  at::Tensor text = embed(ids.masked_fill(is_image, 0).view({1, t})).squeeze(0);  // (T, D)
  at::Tensor labels = torch::tensor(conv.labels, at::kLong);
  std::vector<at::Tensor> parts, label_parts;
  std::int64_t prev = 0;
  for (std::int64_t k = 0; k < n_slots; ++k) {
    const auto pos = conv.image_positions[static_cast<std::size_t>(k)];
    RAGRUSS_CHECK(pos >= prev && pos < t && conv.input_ids[static_cast<std::size_t>(pos)] == kImageTokenIndex,
                  "image slot " << k << " at position " << pos << " is not an image marker");
    parts.push_back(text.narrow(0, prev, pos - prev));
    label_parts.push_back(labels.narrow(0, prev, pos - prev));
    at::Tensor visual = image_features[k].to(text.device(), text.scalar_type());
    RAGRUSS_CHECK(visual.size(1) == text.size(1),
                  "image features have width " << visual.size(1) << " but token embeddings " << text.size(1));
    parts.push_back(visual);
    label_parts.push_back(at::full({visual.size(0)}, kIgnoreIndex, at::kLong));
    prev = pos + 1;
  }
  parts.push_back(text.narrow(0, prev, t - prev));
  label_parts.push_back(labels.narrow(0, prev, t - prev));
  return {at::cat(parts, 0), at::cat(label_parts, 0)};
}

PaddedBatch pad_batch(const std::vector<SplicedSequence>& sequences, bool left_padding) {
  RAGRUSS_CHECK(!sequences.empty(), "pad_batch: no sequences");
  std::int64_t longest = 0;
  for (const auto& s : sequences) longest = std::max(longest, s.embeds.size(0));
  const auto b = static_cast<std::int64_t>(sequences.size()), d = sequences[0].embeds.size(1);
  PaddedBatch out;
  out.embeds = at::zeros({b, longest, d}, sequences[0].embeds.options());
  out.attention_mask =
      at::zeros({b, longest}, at::TensorOptions().dtype(at::kLong).device(sequences[0].embeds.device()));
  out.labels = at::full({b, longest}, kIgnoreIndex, out.attention_mask.options());
  for (std::int64_t i = 0; i < b; ++i) {
    const auto& s = sequences[static_cast<std::size_t>(i)];
    const auto n = s.embeds.size(0);
    RAGRUSS_CHECK(s.embeds.size(1) == d && s.labels.size(0) == n,
                  "pad_batch: sequence " << i << " has embeds " << s.embeds.sizes() << ", labels " << s.labels.sizes());
    const auto offset = left_padding ? longest - n : 0;
    out.embeds[i].narrow(0, offset, n).copy_(s.embeds);
    out.attention_mask[i].narrow(0, offset, n).fill_(1);
    out.labels[i].narrow(0, offset, n).copy_(s.labels);
  }
  return out;
}

}  // namespace ragruss::llm
