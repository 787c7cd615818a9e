// `ragruss tokenize`: token ids (BOS first) and pieces of a text under a SentencePiece tokenizer, as
// the LLaMA tokenizer (HF, legacy: false) encodes it.
#include <iostream>
#include <string>

#include "cli.h"
#include "ragruss/llm/tokenizer.h"

namespace {

struct TokenizeArgs {
  std::string tokenizer;
  std::string text;
  bool no_bos = false;
  bool eos = false;
};

void setup(ragruss::app::Command& cmd) {
  static TokenizeArgs args;
  cmd.app->add_option("--tokenizer", args.tokenizer, "SentencePiece model file (tokenizer.model)")->required();
  cmd.app->add_option("--text", args.text, "text to encode")->required();
  cmd.app->add_flag("--no-bos", args.no_bos, "do not prepend BOS");
  cmd.app->add_flag("--eos", args.eos, "append EOS");
  cmd.reads_options = false;  // every input is a flag
  cmd.run = [] {
    const ragruss::llm::Tokenizer tok = ragruss::llm::Tokenizer::load(args.tokenizer);
    const auto ids = tok.encode(args.text, !args.no_bos, args.eos);
    std::cout << "ids:";
    for (auto id : ids) std::cout << ' ' << id;
    std::cout << "\npieces:";
    for (auto id : ids) std::cout << ' ' << tok.id_to_piece(id);
    std::cout << "\ncount: " << ids.size() << "\n";
  };
}

const ragruss::app::Registration reg{"tokenize", "print the token ids and pieces of a text", setup, 900};

}  // namespace
