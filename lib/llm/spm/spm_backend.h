#pragma once
// Private interface between ragruss_llm and the SentencePiece shim module (libragruss_llm_spm.so).
//
// Why a separately loaded module: Debian's libsentencepiece bundles and exports its own
// protobuf-lite 3.14, while libtorch links libprotobuf 3.21. Linked into one program, the two
// interpose each other (a crash in libprotobuf's static initialisers, or a version-check abort).
// The shim links SentencePiece and is dlopen'ed with RTLD_LOCAL | RTLD_DEEPBIND, so each library
// keeps its own protobuf. Only virtual calls and standard-library types cross this boundary; no
// exceptions do (errors come back as non-empty strings).
#include <string>
#include <unordered_map>
#include <vector>

namespace ragruss::llm::spm {

class Processor {
 public:
  virtual ~Processor() = default;
  virtual std::string load(const std::string& serialized) = 0;
  virtual std::string encode_ids(const std::string& text, std::vector<int>* ids) const = 0;
  virtual std::string encode_pieces(const std::string& text, std::vector<std::string>* pieces) const = 0;
  virtual std::string decode(const std::vector<int>& ids, std::string* text) const = 0;
  virtual int piece_size() const = 0;
  virtual int piece_to_id(const std::string& piece) const = 0;
  virtual std::string id_to_piece(int id) const = 0;
  virtual bool is_control(int id) const = 0;
  virtual int bos_id() const = 0;
  virtual int eos_id() const = 0;
  virtual int unk_id() const = 0;
  virtual int pad_id() const = 0;
  virtual std::string serialized() const = 0;
};

class Backend {
 public:
  virtual ~Backend() = default;
  virtual Processor* new_processor() const = 0;
  // Trains with SentencePieceTrainer; returns "" and fills *model on success.
  virtual std::string train(const std::unordered_map<std::string, std::string>& kwargs,
                            const std::vector<std::string>& sentences, unsigned seed, std::string* model) const = 0;
};

}  // namespace ragruss::llm::spm

// The shim's one exported symbol.
extern "C" ragruss::llm::spm::Backend* ragruss_llm_spm_backend();
