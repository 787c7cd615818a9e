// The SentencePiece shim module: the only code that includes SentencePiece (see spm_backend.h).
#include <dlfcn.h>
#include <sentencepiece_processor.h>
#include <sentencepiece_trainer.h>

#include <iostream>
#include <new>

#include "spm_backend.h"

namespace {

using ragruss::llm::spm::Backend;
using ragruss::llm::spm::Processor;

std::string message(const sentencepiece::util::Status& s) { return s.ok() ? std::string() : s.ToString(); }

class SpProcessor : public Processor {
 public:
  std::string load(const std::string& serialized) override { return message(sp_.LoadFromSerializedProto(serialized)); }
  std::string encode_ids(const std::string& text, std::vector<int>* ids) const override {
    return message(sp_.Encode(text, ids));
  }
  std::string encode_pieces(const std::string& text, std::vector<std::string>* pieces) const override {
    return message(sp_.Encode(text, pieces));
  }
  std::string decode(const std::vector<int>& ids, std::string* text) const override {
    return message(sp_.Decode(ids, text));
  }
  int piece_size() const override { return sp_.GetPieceSize(); }
  int piece_to_id(const std::string& piece) const override { return sp_.PieceToId(piece); }
  std::string id_to_piece(int id) const override { return sp_.IdToPiece(id); }
  bool is_control(int id) const override { return sp_.IsControl(id); }
  int bos_id() const override { return sp_.bos_id(); }
  int eos_id() const override { return sp_.eos_id(); }
  int unk_id() const override { return sp_.unk_id(); }
  int pad_id() const override { return sp_.pad_id(); }
  std::string serialized() const override { return sp_.serialized_model_proto(); }

 private:
  sentencepiece::SentencePieceProcessor sp_;
};

class VectorSentences : public sentencepiece::SentenceIterator {
 public:
  explicit VectorSentences(const std::vector<std::string>& s) : s_(s) {}
  bool done() const override { return i_ >= s_.size(); }
  void Next() override { ++i_; }
  const std::string& value() const override { return s_[i_]; }
  sentencepiece::util::Status status() const override { return {}; }

 private:
  const std::vector<std::string>& s_;
  std::size_t i_ = 0;
};

// Under RTLD_DEEPBIND, SentencePiece binds std::cerr/std::clog/std::cout to libstdc++'s own objects,
// while the program's copy-relocated ones are the ones ios_base::Init constructed. Make the
// deep-bound objects working streams over the program's buffers, so SentencePiece's logging works.
void repair_streams() {
  struct Stream {
    std::ostream* deep;
    const char* symbol;
  };
  for (const Stream& s :
       {Stream{&std::cerr, "_ZSt4cerr"}, Stream{&std::clog, "_ZSt4clog"}, Stream{&std::cout, "_ZSt4cout"}}) {
    auto* global = static_cast<std::ostream*>(::dlsym(RTLD_DEFAULT, s.symbol));
    if (global && global != s.deep) new (s.deep) std::ostream(global->rdbuf());
  }
}

class SpBackend : public Backend {
 public:
  SpBackend() { repair_streams(); }
  Processor* new_processor() const override { return new SpProcessor(); }
  std::string train(const std::unordered_map<std::string, std::string>& kwargs,
                    const std::vector<std::string>& sentences, unsigned seed, std::string* model) const override {
    try {
      sentencepiece::SetRandomGeneratorSeed(seed);
      VectorSentences it(sentences);
      return message(sentencepiece::SentencePieceTrainer::Train(kwargs, &it, model));
    } catch (const std::exception& e) {
      return e.what();
    }
  }
};

}  // namespace

extern "C" __attribute__((visibility("default"))) Backend* ragruss_llm_spm_backend() {
  static SpBackend backend;
  return &backend;
}
