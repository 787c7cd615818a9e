#include "ragruss/llm/tokenizer.h"

#include <memory>
#include <mutex>
#include <unordered_map>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "spm_backend.h"

namespace ragruss::llm {

namespace {

// ---- minimal protobuf editing: ModelProto.normalizer_spec (field 3).add_dummy_prefix (field 3) ----
// The SentencePiece headers expose no ModelProto definition, so the one switch HF's non-legacy mode
// flips is set on the wire format: a trailing "add_dummy_prefix: false" inside normalizer_spec
// overrides any earlier value (protobuf: the last scalar wins).
bool read_varint(const std::string& b, std::size_t& i, std::uint64_t& out) {
  out = 0;
  for (int shift = 0; shift < 64 && i < b.size(); shift += 7) {
    const auto c = static_cast<unsigned char>(b[i++]);
    out |= static_cast<std::uint64_t>(c & 0x7f) << shift;
    if (c < 0x80) return true;
  }
  return false;
}

void write_varint(std::string& b, std::uint64_t v) {
  while (v >= 0x80) {
    b.push_back(static_cast<char>((v & 0x7f) | 0x80));
    v >>= 7;
  }
  b.push_back(static_cast<char>(v));
}

std::string without_dummy_prefix(const std::string& proto, const std::string& label) {
  std::string out;
  bool found = false;
  std::size_t i = 0;
  while (i < proto.size()) {
    const std::size_t start = i;
    std::uint64_t tag = 0;
    RAGRUSS_CHECK(read_varint(proto, i, tag), label << ": malformed SentencePiece model");
    const auto field = tag >> 3, wire = tag & 7;
    std::uint64_t len = 0;
    switch (wire) {
      case 0:
        RAGRUSS_CHECK(read_varint(proto, i, len), label << ": malformed SentencePiece model");
        break;
      case 1:
        i += 8;
        break;
      case 5:
        i += 4;
        break;
      case 2:
        RAGRUSS_CHECK(read_varint(proto, i, len) && i + len <= proto.size(),
                      label << ": malformed SentencePiece model");
        if (field == 3) {
          std::string spec = proto.substr(i, len);
          spec.push_back(static_cast<char>(3 << 3 | 0));  // add_dummy_prefix, varint
          spec.push_back(0);
          write_varint(out, tag);
          write_varint(out, spec.size());
          out += spec;
          found = true;
          i += len;
          continue;
        }
        i += len;
        break;
      default:
        RAGRUSS_FAIL(label << ": malformed SentencePiece model (wire type " << wire << ")");
    }
    RAGRUSS_CHECK(i <= proto.size(), label << ": malformed SentencePiece model (truncated)");
    out.append(proto, start, i - start);
  }
  if (!found) {
    write_varint(out, 3 << 3 | 2);
    write_varint(out, 2);
    out.push_back(static_cast<char>(3 << 3 | 0));
    out.push_back(0);
  }
  return out;
}

std::vector<std::int64_t> to_int64(const std::vector<int>& ids) { return {ids.begin(), ids.end()}; }

}  // namespace

namespace spm {
const Backend& backend();  // spm_loader.cpp
}

struct Tokenizer::Impl {
  std::string label;
  std::unique_ptr<spm::Processor> plain;         // the model as stored (dummy prefix on)
  std::unique_ptr<spm::Processor> continuation;  // dummy prefix off
};

Tokenizer::Tokenizer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Tokenizer::Tokenizer(Tokenizer&&) noexcept = default;
Tokenizer& Tokenizer::operator=(Tokenizer&&) noexcept = default;
Tokenizer::~Tokenizer() = default;

Tokenizer Tokenizer::from_serialized(const std::string& bytes, const std::string& label) {
  auto impl = std::make_unique<Impl>();
  impl->label = label;
  impl->plain.reset(spm::backend().new_processor());
  impl->continuation.reset(spm::backend().new_processor());
  std::string error = impl->plain->load(bytes);
  RAGRUSS_CHECK(error.empty(), label << ": not a SentencePiece model: " << error);
  error = impl->continuation->load(without_dummy_prefix(bytes, label));
  RAGRUSS_CHECK(error.empty(), label << ": not a SentencePiece model: " << error);
  RAGRUSS_CHECK(impl->plain->bos_id() >= 0 && impl->plain->eos_id() >= 0,
                label << ": the tokenizer defines no BOS/EOS pieces (bos_id " << impl->plain->bos_id() << ", eos_id "
                      << impl->plain->eos_id() << ")");
  return Tokenizer(std::move(impl));
}

Tokenizer Tokenizer::load(const std::filesystem::path& model_file) {
  const std::string bytes = with_context("loading tokenizer", [&] { return read_text_file(model_file); });
  return from_serialized(bytes, model_file.string());
}

std::vector<std::int64_t> Tokenizer::encode_plain(const std::string& text) const {
  std::vector<int> ids;
  const std::string error = impl_->plain->encode_ids(text, &ids);
  RAGRUSS_CHECK(error.empty(), impl_->label << ": encoding failed: " << error);
  return to_int64(ids);
}

std::vector<std::int64_t> Tokenizer::encode_continuation(const std::string& text) const {
  std::vector<int> ids;
  const std::string error = impl_->continuation->encode_ids(text, &ids);
  RAGRUSS_CHECK(error.empty(), impl_->label << ": encoding failed: " << error);
  return to_int64(ids);
}

std::vector<std::int64_t> Tokenizer::encode(const std::string& text, bool add_bos, bool add_eos) const {
  std::vector<std::int64_t> ids;
  if (add_bos) ids.push_back(bos_id());
  auto pieces = encode_plain(text);
  ids.insert(ids.end(), pieces.begin(), pieces.end());
  if (add_eos) ids.push_back(eos_id());
  return ids;
}

std::vector<std::string> Tokenizer::encode_pieces(const std::string& text) const {
  std::vector<std::string> pieces;
  const std::string error = impl_->plain->encode_pieces(text, &pieces);
  RAGRUSS_CHECK(error.empty(), impl_->label << ": encoding failed: " << error);
  return pieces;
}

std::string Tokenizer::decode(const std::vector<std::int64_t>& ids) const {
  std::vector<int> narrow;
  narrow.reserve(ids.size());
  for (auto id : ids) {
    RAGRUSS_CHECK(id >= 0 && id < vocab_size(),
                  impl_->label << ": token id " << id << " outside [0, " << vocab_size() << ")");
    narrow.push_back(static_cast<int>(id));
  }
  std::string text;
  const std::string error = impl_->plain->decode(narrow, &text);
  RAGRUSS_CHECK(error.empty(), impl_->label << ": decoding failed: " << error);
  return text;
}

std::int64_t Tokenizer::vocab_size() const { return impl_->plain->piece_size(); }
std::int64_t Tokenizer::bos_id() const { return impl_->plain->bos_id(); }
std::int64_t Tokenizer::eos_id() const { return impl_->plain->eos_id(); }
std::int64_t Tokenizer::unk_id() const { return impl_->plain->unk_id(); }
std::int64_t Tokenizer::pad_id() const { return impl_->plain->pad_id(); }
std::int64_t Tokenizer::piece_to_id(const std::string& piece) const { return impl_->plain->piece_to_id(piece); }
std::string Tokenizer::id_to_piece(std::int64_t id) const {
  RAGRUSS_CHECK(id >= 0 && id < vocab_size(),
                impl_->label << ": token id " << id << " outside [0, " << vocab_size() << ")");
  return impl_->plain->id_to_piece(static_cast<int>(id));
}
bool Tokenizer::is_control(std::int64_t id) const {
  return id >= 0 && id < vocab_size() && impl_->plain->is_control(static_cast<int>(id));
}
std::string Tokenizer::serialized() const { return impl_->plain->serialized(); }
void Tokenizer::save(const std::filesystem::path& model_file) const { write_file_atomic(model_file, serialized()); }

void Tokenizer::check_fits(std::int64_t model_vocab_size, const std::string& model_name) const {
  RAGRUSS_CHECK(vocab_size() <= model_vocab_size, "tokenizer " << impl_->label << " has " << vocab_size()
                                                               << " pieces but model " << model_name << " embeds only "
                                                               << model_vocab_size << " tokens");
}

// ---- training ------------------------------------------------------------------------------------
namespace {

std::mutex& trainer_mutex() {
  static std::mutex m;  // SentencePiece's seed is process-global
  return m;
}

}  // namespace

Tokenizer train_tokenizer(const std::vector<std::string>& sentences, const TokenizerTrainOptions& o) {
  RAGRUSS_CHECK(!sentences.empty(), "tokenizer training: no sentences");
  RAGRUSS_CHECK(o.model_type == "unigram" || o.model_type == "bpe",
                "tokenizer training: model_type \"" << o.model_type << "\" (expected unigram or bpe)");
  std::string symbols;
  for (const auto& s : o.user_defined_symbols) {
    RAGRUSS_CHECK(!s.empty() && s.find(',') == std::string::npos,
                  "tokenizer training: user-defined symbol \"" << s << "\" must be non-empty and contain no comma");
    symbols += (symbols.empty() ? "" : ",") + s;
  }
  std::unordered_map<std::string, std::string> kwargs = {
      {"model_type", o.model_type},
      {"vocab_size", std::to_string(o.vocab_size)},
      {"character_coverage", std::to_string(o.character_coverage)},
      {"byte_fallback", o.byte_fallback ? "true" : "false"},
      {"split_digits", o.split_digits ? "true" : "false"},
      {"hard_vocab_limit", o.hard_vocab_limit ? "true" : "false"},
      {"max_sentence_length", std::to_string(o.max_sentence_length)},
      {"unk_id", "0"},
      {"bos_id", "1"},
      {"eos_id", "2"},
      {"pad_id", "-1"},
      // LLaMA's normaliser: text kept as is, spaces not collapsed (decode(encode(x)) == x).
      {"normalization_rule_name", "identity"},
      {"remove_extra_whitespaces", "false"},
      {"allow_whitespace_only_pieces", "true"},
      // Determinism: one thread, every sentence, in order.
      {"num_threads", "1"},
      {"input_sentence_size", "0"},
      {"shuffle_input_sentence", "false"},
      {"model_prefix", ""},
      {"minloglevel", "1"},  // warnings and errors only (training prints pages of progress otherwise)
  };
  if (!symbols.empty()) kwargs["user_defined_symbols"] = symbols;
  std::string model;
  {
    std::lock_guard<std::mutex> lock(trainer_mutex());
    const std::string error = spm::backend().train(kwargs, sentences, o.seed, &model);
    RAGRUSS_CHECK(error.empty(), "tokenizer training failed: " << error);
  }
  return Tokenizer::from_serialized(model, "trained tokenizer");
}

}  // namespace ragruss::llm
