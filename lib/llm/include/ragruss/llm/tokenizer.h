#pragma once
// SentencePiece tokenizer as the Hugging Face LLaMA tokenizer with `legacy: false` uses it
// (tokenizer.model; BOS 1, EOS 2), and training a new small vocabulary for the embedded default.
//
// How text is encoded (HF LlamaTokenizer, legacy = false, reasoned from its source):
//  - plain text: HF prepends "▁" and encodes with the model's add_dummy_prefix switched off, which is
//    exactly SentencePiece's own encoding with add_dummy_prefix on: encode("Hello") = [15043] ("▁Hello")
//    for the LLaMA-2 model; encode() returns these ids with BOS (and optionally EOS) added.
//  - text that follows a special token inside one string ("</s>USER: ...") gets no leading "▁":
//    encode_continuation() gives those ids (SentencePiece with add_dummy_prefix off).
// No torch here: ids are std::vector<int64_t>.
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "ragruss/core/config.h"

namespace ragruss::llm {

class Tokenizer {
 public:
  // Loads a SentencePiece model file; a missing or malformed file throws Error naming it.
  static Tokenizer load(const std::filesystem::path& model_file);
  // From the serialized model proto (the bytes of a tokenizer.model); `label` names it in errors.
  static Tokenizer from_serialized(const std::string& bytes, const std::string& label);
  Tokenizer(Tokenizer&&) noexcept;
  Tokenizer& operator=(Tokenizer&&) noexcept;
  ~Tokenizer();

  // Text -> ids as HF encodes a whole string: [BOS] + pieces (+ [EOS]).
  std::vector<std::int64_t> encode(const std::string& text, bool add_bos = true, bool add_eos = false) const;
  // Pieces only, with the dummy "▁" prefix (a segment that starts a prompt or follows an image).
  std::vector<std::int64_t> encode_plain(const std::string& text) const;
  // Pieces only, without the dummy prefix (a segment that follows a special token such as "</s>").
  std::vector<std::int64_t> encode_continuation(const std::string& text) const;
  std::vector<std::string> encode_pieces(const std::string& text) const;  // pieces of encode_plain
  // Ids -> text; BOS/EOS/pad (control ids) are dropped, byte-fallback pieces decoded.
  std::string decode(const std::vector<std::int64_t>& ids) const;

  std::int64_t vocab_size() const;
  std::int64_t bos_id() const;
  std::int64_t eos_id() const;
  std::int64_t unk_id() const;
  std::int64_t pad_id() const;  // -1 when the model has none
  // Piece <-> id; an unknown piece gives unk_id(), an out-of-range id throws.
  std::int64_t piece_to_id(const std::string& piece) const;
  std::string id_to_piece(std::int64_t id) const;
  bool is_control(std::int64_t id) const;
  // The serialized model (to copy it into a bundle or write it next to a model).
  std::string serialized() const;
  void save(const std::filesystem::path& model_file) const;  // atomic

  // Throws Error unless every id fits a model with `model_vocab_size` embeddings.
  void check_fits(std::int64_t model_vocab_size, const std::string& model_name) const;

 private:
  struct Impl;
  explicit Tokenizer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Options for training a new vocabulary (SentencePieceTrainer). Ids follow LLaMA: unk 0, BOS 1,
// EOS 2, no pad. Training is deterministic: a single thread, every sentence used (no sampling or
// shuffling), a fixed random seed.
struct TokenizerTrainOptions {
  std::int64_t vocab_size = 1000;                               // pieces including the specials, >= 8
  std::string model_type = "unigram";                           // unigram | bpe
  double character_coverage = 1.0;                              // share of characters covered, (0, 1]
  std::vector<std::string> user_defined_symbols = {"<image>"};  // always single pieces
  bool byte_fallback = true;                 // unknown characters become <0xNN> byte pieces, as LLaMA
  bool split_digits = true;                  // digits are single pieces, as LLaMA
  std::int64_t max_sentence_length = 16384;  // bytes; longer lines are skipped by SentencePiece
  std::uint32_t seed = 0;                    // SentencePiece's random generator seed
  // false: vocab_size is an upper bound (SentencePiece's hard_vocab_limit), for texts too repetitive to
  // fill it; the vocabulary then has as many pieces as the text supports.
  bool hard_vocab_limit = true;
  template <class V>
  void fields(V& v) {
    v("vocab_size", vocab_size, config::at_least(8));
    v("model_type", model_type, config::one_of({"unigram", "bpe"}));
    v("character_coverage", character_coverage, config::Range{0.0, 1.0, true, false});
    v("user_defined_symbols", user_defined_symbols);
    v("byte_fallback", byte_fallback);
    v("split_digits", split_digits);
    v("max_sentence_length", max_sentence_length, config::at_least(1));
    v("seed", seed);
    v("hard_vocab_limit", hard_vocab_limit);
  }
};

// Trains on `sentences` (one training sentence each) and returns the tokenizer; same sentences and
// options give the same model bytes.
Tokenizer train_tokenizer(const std::vector<std::string>& sentences, const TokenizerTrainOptions& options);

}  // namespace ragruss::llm
