#include "ragruss/llm/tokenizer.h"

#include <gtest/gtest.h>

#include "ragruss/core/error.h"
#include "support/test_support.h"

namespace ragruss::llm {
namespace {

using Ids = std::vector<std::int64_t>;
const char* kLlama2 = "reference/llama2/tokenizer.model";

TEST(TokenizerLlama2, SizeAndSpecialIds) {
  RAGRUSS_REQUIRE_SHARED(file, kLlama2);
  Tokenizer tok = Tokenizer::load(file);
  EXPECT_EQ(tok.vocab_size(), 32000);
  EXPECT_EQ(tok.bos_id(), 1);
  EXPECT_EQ(tok.eos_id(), 2);
  EXPECT_EQ(tok.unk_id(), 0);
  EXPECT_EQ(tok.id_to_piece(1), "<s>");
  EXPECT_EQ(tok.id_to_piece(2), "</s>");
  EXPECT_EQ(tok.piece_to_id("\xE2\x96\x81Hello"), 15043);
  EXPECT_TRUE(tok.is_control(1));
}

TEST(TokenizerLlama2, KnownIds) {
  RAGRUSS_REQUIRE_SHARED(file, kLlama2);
  Tokenizer tok = Tokenizer::load(file);
  // HF LlamaTokenizer (legacy: false): "Hello" -> [1, 15043], "Hello world" -> [1, 15043, 3186].
  EXPECT_EQ(tok.encode("Hello"), (Ids{1, 15043}));
  EXPECT_EQ(tok.encode("Hello world"), (Ids{1, 15043, 3186}));
  EXPECT_EQ(tok.encode("Hello", false, true), (Ids{15043, 2}));
  // After a special token there is no dummy prefix: "USER" is piece 11889, not "▁USER".
  EXPECT_EQ(tok.encode_continuation("USER"), (Ids{11889}));
  EXPECT_EQ(tok.encode_continuation(":"), (Ids{29901}));
  EXPECT_NE(tok.encode_plain("USER"), (Ids{11889}));
  // A newline is the byte piece <0x0A> (13); a leading one gets the lone "▁" (29871) first.
  EXPECT_EQ(tok.encode_plain("\n"), (Ids{29871, 13}));
}

TEST(TokenizerLlama2, RoundTrips) {
  RAGRUSS_REQUIRE_SHARED(file, kLlama2);
  Tokenizer tok = Tokenizer::load(file);
  for (const std::string text :
       {"Hello world", "Examine CCA proximal", "The carotid bulb is reached.", "two  spaces and\ttab\nnewline",
        "ünïcödé 超声 \xF0\x9F\xA9\xBA", "123456 mm, 10.5 deg", "  leading and trailing  "}) {
    EXPECT_EQ(tok.decode(tok.encode(text)), text);
    EXPECT_EQ(tok.decode(tok.encode(text, true, true)), text);  // BOS/EOS drop out of the text
    // Decoding drops one leading "▁" (the dummy prefix), so only texts without a leading space.
    if (text[0] != ' ') EXPECT_EQ(tok.decode(tok.encode_continuation(text)), text);
  }
  auto pieces = tok.encode_pieces("Hello world");
  EXPECT_EQ(pieces, (std::vector<std::string>{"\xE2\x96\x81Hello", "\xE2\x96\x81world"}));
}

TEST(TokenizerLlama2, VocabularyLargerThanModel) {
  RAGRUSS_REQUIRE_SHARED(file, kLlama2);
  Tokenizer tok = Tokenizer::load(file);
  EXPECT_NO_THROW(tok.check_fits(32000, "vicuna"));
  try {
    tok.check_fits(1000, "hf_tiny/llama");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("32000"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("hf_tiny/llama"), std::string::npos) << e.what();
  }
}

TEST(Tokenizer, BadFiles) {
  ragruss::test::TempDir dir;
  EXPECT_THROW(Tokenizer::load(dir / "absent.model"), Error);
  ragruss::test::write_text(dir / "bad.model", "this is not a protobuf");
  try {
    Tokenizer::load(dir / "bad.model");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.model"), std::string::npos) << e.what();
  }
}

std::vector<std::string> corpus() {
  std::vector<std::string> lines;
  const char* stages[] = {"Examine CCA proximal",        "Examine CCA distal",         "Examine bifurcation",
                          "Transverse scan completed",   "Return to carotid bulb",     "Return completed",
                          "Rotate to longitudinal view", "Longitudinal scan completed"};
  const char* reasons[] = {"Thyroid is near the CCA", "Thyroid is not visible",
                           "The lumen is clearly divided into ICA and ECA",
                           "ICA and ECA gradually converge into a single lumen"};
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 4; ++j) {
      lines.push_back(std::string("<image>\nWhich stage is this? The current stage is ") + stages[i] + ".");
      lines.push_back(std::string("Why? ") + reasons[j] + ". Next: tracking forward " + std::to_string(i * 4 + j) +
                      " mm.");
    }
  return lines;
}

TEST(TokenizerTraining, DeterministicWithUserSymbols) {
  TokenizerTrainOptions o;
  o.vocab_size = 340;  // 256 byte pieces + the corpus characters + a few dozen pieces
  Tokenizer a = train_tokenizer(corpus(), o);
  Tokenizer b = train_tokenizer(corpus(), o);
  EXPECT_EQ(a.serialized(), b.serialized());
  EXPECT_EQ(a.vocab_size(), 340);
  EXPECT_EQ(a.bos_id(), 1);
  EXPECT_EQ(a.eos_id(), 2);
  EXPECT_EQ(a.unk_id(), 0);
  const std::int64_t image = a.piece_to_id("<image>");
  EXPECT_NE(image, a.unk_id());
  // "<image>" is always one piece, whatever surrounds it.
  auto ids = a.encode_plain("see<image>here");
  EXPECT_NE(std::find(ids.begin(), ids.end(), image), ids.end());
  const std::string text = "Examine CCA distal: Thyroid is not visible, 42 mm";
  EXPECT_EQ(a.decode(a.encode(text)), text);
  // Characters never seen fall back to bytes and still round-trip.
  EXPECT_EQ(a.decode(a.encode("Zürich")), "Zürich");

  ragruss::test::TempDir dir;
  a.save(dir / "tokenizer.model");
  EXPECT_EQ(Tokenizer::load(dir / "tokenizer.model").serialized(), a.serialized());
}

TEST(TokenizerTraining, BpeAndBadOptions) {
  TokenizerTrainOptions o;
  o.vocab_size = 330;
  o.model_type = "bpe";
  Tokenizer t = train_tokenizer(corpus(), o);
  EXPECT_EQ(t.vocab_size(), 330);
  EXPECT_EQ(t.decode(t.encode("Return completed")), "Return completed");
  o.model_type = "word2vec";
  EXPECT_THROW(train_tokenizer(corpus(), o), Error);
  o.model_type = "unigram";
  o.vocab_size = 100000;  // more pieces than the corpus can give
  EXPECT_THROW(train_tokenizer(corpus(), o), Error);
  EXPECT_THROW(train_tokenizer({}, TokenizerTrainOptions{}), Error);
}

}  // namespace
}  // namespace ragruss::llm
