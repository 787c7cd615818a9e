#include "ragruss/llm/conversation.h"

#include <gtest/gtest.h>

#include "llm_test_util.h"
#include "ragruss/core/error.h"
#include "support/test_support.h"

namespace ragruss::llm {
namespace {

using Ids = std::vector<std::int64_t>;
const char* kSystem =
    "A chat between a curious user and an artificial intelligence assistant. The assistant gives helpful, "
    "detailed, and polite answers to the user's questions.";

std::vector<Message> two_turns() {
  return {{"human", "Which stage is this?"},
          {"gpt", "Examine CCA proximal"},
          {"human", "Why?"},
          {"gpt", "Thyroid is near the CCA"}};
}

TEST(Conversation, RendersVicunaV1) {
  EXPECT_EQ(render_prompt(two_turns()), std::string(kSystem) +
                                            " USER: Which stage is this? ASSISTANT: Examine CCA proximal</s>"
                                            "USER: Why? ASSISTANT: Thyroid is near the CCA</s>");
  EXPECT_EQ(render_prompt({{"human", "Hi"}, {"gpt", ""}}), std::string(kSystem) + " USER: Hi ASSISTANT:");
  EXPECT_THROW(render_prompt({{"gpt", "Hi"}}), Error);
  EXPECT_THROW(render_prompt({{"human", "a"}, {"human", "b"}}), Error);
}

// What the HF tokenizer (legacy: false) gives for the whole rendered prompt: "</s>" is the special
// EOS token, the text after it is encoded without the dummy prefix.
Ids whole_string_ids(const Tokenizer& tok, const std::string& prompt) {
  Ids ids = {tok.bos_id()};
  std::size_t pos = 0;
  bool first = true;
  while (pos <= prompt.size()) {
    const auto hit = prompt.find("</s>", pos);
    const std::string chunk = prompt.substr(pos, hit == std::string::npos ? std::string::npos : hit - pos);
    if (!chunk.empty()) {
      Ids part = first ? tok.encode_plain(chunk) : tok.encode_continuation(chunk);
      ids.insert(ids.end(), part.begin(), part.end());
    }
    first = false;
    if (hit == std::string::npos) break;
    ids.push_back(tok.eos_id());
    pos = hit + 4;
  }
  return ids;
}

TEST(ConversationLlama2, SegmentsEqualWholeStringAndLabelsCoverAnswers) {
  RAGRUSS_REQUIRE_SHARED(file, "reference/llama2/tokenizer.model");
  Tokenizer tok = Tokenizer::load(file);
  auto messages = two_turns();
  TokenizedConversation conv = tokenize_conversation(tok, messages);
  ASSERT_EQ(conv.input_ids.size(), conv.labels.size());
  EXPECT_EQ(conv.input_ids.front(), 1);
  EXPECT_EQ(std::count(conv.input_ids.begin(), conv.input_ids.end(), 1), 1);  // BOS once
  // Segment-wise ids equal the tokenisation of the whole rendered prompt.
  EXPECT_EQ(conv.input_ids, whole_string_ids(tok, render_prompt(messages)));

  // Labelled tokens: exactly the two answers, each followed by its EOS.
  std::vector<Ids> spans;
  for (std::size_t i = 0; i < conv.labels.size(); ++i) {
    if (conv.labels[i] == kIgnoreIndex) continue;
    EXPECT_EQ(conv.labels[i], conv.input_ids[i]);
    if (i == 0 || conv.labels[i - 1] == kIgnoreIndex) spans.emplace_back();
    spans.back().push_back(conv.labels[i]);
  }
  ASSERT_EQ(spans.size(), 2u);
  for (std::size_t k = 0; k < 2; ++k) {
    EXPECT_EQ(spans[k].back(), 2);
    Ids answer(spans[k].begin(), spans[k].end() - 1);
    EXPECT_EQ(tok.decode(answer), messages[2 * k + 1].value);
    EXPECT_EQ(answer, tok.encode_plain(messages[2 * k + 1].value));
  }
  // Every EOS is labelled, and nothing outside the answer segments is.
  for (const auto& s : conv.segments) {
    for (auto i = s.begin; i < s.end; ++i) {
      const bool labelled = conv.labels[static_cast<std::size_t>(i)] != kIgnoreIndex;
      EXPECT_EQ(labelled, s.kind == Segment::Kind::answer || s.kind == Segment::Kind::eos);
    }
  }
  // The second user turn follows "</s>": no dummy prefix, so it starts with the piece "USER".
  const auto second = std::find_if(conv.segments.begin() + 3, conv.segments.end(),
                                   [](const Segment& s) { return s.kind == Segment::Kind::context; });
  ASSERT_NE(second, conv.segments.end());
  EXPECT_FALSE(second->dummy_prefix);
  EXPECT_EQ(conv.input_ids[static_cast<std::size_t>(second->begin)], 11889);
}

TEST(ConversationLlama2, ImagesBecomeSlotsInOrder) {
  RAGRUSS_REQUIRE_SHARED(file, "reference/llama2/tokenizer.model");
  Tokenizer tok = Tokenizer::load(file);
  std::vector<Message> messages = {{"human", "<image>\n<image>\nWhich stage is this?"},
                                   {"gpt", "Examine CCA distal"},
                                   {"human", "Context: <image> then?"},
                                   {"gpt", ""}};
  TokenizedConversation conv = tokenize_conversation(tok, messages);
  ASSERT_EQ(conv.image_positions.size(), 3u);
  for (auto p : conv.image_positions) {
    EXPECT_EQ(conv.input_ids[static_cast<std::size_t>(p)], kImageTokenIndex);
    EXPECT_EQ(conv.labels[static_cast<std::size_t>(p)], kIgnoreIndex);
  }
  EXPECT_TRUE(std::is_sorted(conv.image_positions.begin(), conv.image_positions.end()));
  // As LLaVA's tokenizer_image_token: the chunk after an image is a fresh string ("▁", "<0x0A>", ...).
  const auto after = static_cast<std::size_t>(conv.image_positions[0] + 1);
  EXPECT_EQ(conv.input_ids[after], 29871);
  EXPECT_EQ(conv.input_ids[after + 1], 13);
  // The generation prompt ends with "ASSISTANT:" and carries no labels after the first answer.
  EXPECT_EQ(std::count(conv.input_ids.begin(), conv.input_ids.end(), 2), 1);
  Ids text_ids;
  for (auto id : conv.input_ids)
    if (id != kImageTokenIndex) text_ids.push_back(id);
  const std::string text = tok.decode(text_ids);
  EXPECT_EQ(text.substr(text.size() - 16), "then? ASSISTANT:");
  EXPECT_EQ(std::count_if(conv.labels.begin(), conv.labels.end(), [](auto l) { return l != kIgnoreIndex; }),
            static_cast<long>(tok.encode_plain("Examine CCA distal").size() + 1));
}

TEST(ConversationLlama2, SpliceExpandsSlots) {
  RAGRUSS_REQUIRE_SHARED(file, "reference/llama2/tokenizer.model");
  Tokenizer tok = Tokenizer::load(file);
  TokenizedConversation conv =
      tokenize_conversation(tok, {{"human", "<image>\nfirst <image>\nsecond"}, {"gpt", "Return completed"}});
  const std::int64_t d = 8, p = 5;
  at::Tensor table = torch::randn({32000, d});
  auto embed = [&](const at::Tensor& ids) { return table.index_select(0, ids.view(-1)).view({1, -1, d}); };
  at::Tensor images = torch::randn({2, p, d});
  SplicedSequence s = splice_image_embeddings(conv, images, embed);
  const auto t = static_cast<std::int64_t>(conv.input_ids.size());
  ASSERT_EQ(s.embeds.sizes(), (std::vector<std::int64_t>{t + 2 * (p - 1), d}));
  ASSERT_EQ(s.labels.size(0), t + 2 * (p - 1));
  const auto p0 = conv.image_positions[0], p1 = conv.image_positions[1] + (p - 1);
  EXPECT_TRUE(s.embeds.narrow(0, p0, p).equal(images[0]));
  EXPECT_TRUE(s.embeds.narrow(0, p1, p).equal(images[1]));
  EXPECT_TRUE((s.labels.narrow(0, p0, p) == kIgnoreIndex).all().item<bool>());
  // Text rows are the token embeddings, labels shifted by the expansion.
  EXPECT_TRUE(s.embeds[p0 - 1].equal(table[conv.input_ids[static_cast<std::size_t>(p0 - 1)]]));
  EXPECT_EQ(s.labels[-1].item<std::int64_t>(), 2);
  EXPECT_EQ((s.labels != kIgnoreIndex).sum().item<std::int64_t>(),
            static_cast<std::int64_t>(tok.encode_plain("Return completed").size() + 1));
  EXPECT_THROW(splice_image_embeddings(conv, torch::randn({1, p, d}), embed), Error);  // 2 slots, 1 image

  PaddedBatch right = pad_batch({s, {s.embeds.narrow(0, 0, 3), s.labels.narrow(0, 0, 3)}}, false);
  EXPECT_EQ(right.attention_mask[1].sum().item<std::int64_t>(), 3);
  EXPECT_EQ(right.attention_mask[1][0].item<std::int64_t>(), 1);
  EXPECT_EQ(right.labels[1][-1].item<std::int64_t>(), kIgnoreIndex);
  PaddedBatch left = pad_batch({s, {s.embeds.narrow(0, 0, 3), s.labels.narrow(0, 0, 3)}}, true);
  EXPECT_EQ(left.attention_mask[1][-1].item<std::int64_t>(), 1);
  EXPECT_TRUE(left.embeds[1][-1].equal(s.embeds[2]));
}

}  // namespace
}  // namespace ragruss::llm
