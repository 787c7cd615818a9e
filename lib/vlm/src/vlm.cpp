#include "ragruss/vlm/vlm.h"

#include <cmath>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/llm/lora.h"

namespace fs = std::filesystem;

namespace ragruss::vlm {

ProjectorImpl::ProjectorImpl(const ProjectorOptions& o) : options_(o) {
  RAGRUSS_CHECK(o.input_dim > 0 && o.output_dim > 0, "projector: input_dim " << o.input_dim << " and output_dim "
                                                                             << o.output_dim
                                                                             << " must be resolved (> 0)");
  const int hidden = o.hidden_dim > 0 ? o.hidden_dim : o.output_dim;
  fc1 = register_module("0", torch::nn::Linear(o.input_dim, hidden));
  fc2 = register_module("2", torch::nn::Linear(hidden, o.output_dim));
}

at::Tensor ProjectorImpl::forward(const at::Tensor& x) {
  at::Tensor h = fc2(torch::gelu(fc1(x)));
  return options_.type == "paper" ? torch::gelu(h) : h;
}

at::Tensor VlmModel::project(const at::Tensor& patches) {
  RAGRUSS_CHECK(patches.dim() == 3 && patches.size(2) == spec.projector.input_dim,
                "image features " << patches.sizes() << " do not fit the projector (expected (N, P, "
                                  << spec.projector.input_dim << "))");
  at::Tensor x = patches.to(llm->device(), at::kFloat);
  if (const int n = spec.projector.pool; n > 0) {
    const auto grid = static_cast<std::int64_t>(std::lround(std::sqrt(static_cast<double>(x.size(1)))));
    RAGRUSS_CHECK(grid * grid == x.size(1) && grid >= n,
                  "projector.pool " << n << ": the frames' " << x.size(1)
                                    << " patch tokens are not a square grid of at least " << n << " x " << n);
    x = torch::adaptive_avg_pool2d(x.view({x.size(0), grid, grid, x.size(2)}).permute({0, 3, 1, 2}), {n, n})
            .flatten(2)
            .transpose(1, 2);
  }
  return projector->forward(x).to(llm->dtype());
}

std::vector<llm::Message> to_messages(const nlohmann::ordered_json& conversations) {
  std::vector<llm::Message> out;
  for (const auto& t : conversations)
    out.push_back({t.at("from").get<std::string>(), t.at("value").get<std::string>()});
  return out;
}

llm::TokenizedConversation VlmModel::tokenize(const nlohmann::ordered_json& conversations) const {
  return llm::tokenize_conversation(*tokenizer, to_messages(conversations), spec.conversation);
}

llm::SplicedSequence VlmModel::splice(const llm::TokenizedConversation& conversation, const at::Tensor& patches) {
  return splice_projected(conversation, conversation.image_positions.empty() ? at::Tensor() : project(patches));
}

llm::SplicedSequence VlmModel::splice_projected(const llm::TokenizedConversation& conversation,
                                                const at::Tensor& visual) {
  return llm::splice_image_embeddings(conversation, visual, [&](const at::Tensor& ids) { return llm->embed(ids); });
}

void check_tokenizer_covers(const llm::Tokenizer& tok, const std::vector<std::string>& strings,
                            const std::string& name) {
  for (const auto& s : strings) {
    const auto ids = tok.encode_plain(s);
    for (auto id : ids)
      RAGRUSS_CHECK(id != tok.unk_id(), name << ": cannot encode \"" << s
                                             << "\" (unknown pieces; train the tokenizer on "
                                             << "this workflow's text)");
    RAGRUSS_CHECK(tok.decode(ids) == s, name << ": \"" << s << "\" decodes as \"" << tok.decode(ids) << "\"");
  }
}

void load_llm_folder(const fs::path& dir, const llm::LlamaLoadOptions& options, VlmModel& m) {
  with_context("loading the language model " + dir.string(), [&] {
    const fs::path tok_file = dir / kTokenizerFile;
    RAGRUSS_CHECK_FOUND(fs::exists(tok_file), tok_file.string()
                                                  << ": no such file (an LLM folder holds its tokenizer.model)");
    m.tokenizer = std::make_shared<llm::Tokenizer>(llm::Tokenizer::load(tok_file));
    m.llm = llm::load_llama(dir, options);
    m.tokenizer->check_fits(m.llm->config().vocab_size, dir.string());
    m.llm_dir = dir;
  });
}

VlmModel load_vlm(const fs::path& dir, const llm::LlamaLoadOptions& options) {
  return with_context("loading the vision-language model " + dir.string(), [&] {
    const fs::path spec_file = dir / kVlmSpecFile;
    RAGRUSS_CHECK_FOUND(fs::exists(spec_file),
                        spec_file.string() << ": no such file (not a model folder of pretrain-projector or finetune)");
    VlmModel m;
    config::read(config::load_file(spec_file), m.spec);
    fs::path llm_dir = m.spec.llm;
    if (llm_dir.is_relative()) llm_dir = dir / llm_dir;
    load_llm_folder(llm_dir, options, m);
    RAGRUSS_CHECK(m.spec.projector.output_dim == m.llm->config().hidden_size,
                  spec_file.string() << ": projector.output_dim " << m.spec.projector.output_dim
                                     << " differs from the LLM width " << m.llm->config().hidden_size);
    m.projector = Projector(m.spec.projector);
    checkpoint::load_into(*m.projector, checkpoint::read_safetensors(dir / kProjectorFile).tensors);
    m.projector->to(m.llm->device());
    m.projector->eval();
    if (!m.spec.adapter.empty()) {
      llm::load_lora(m.llm, dir / m.spec.adapter);
      m.llm->set_precision(m.llm->precision());  // adapters in the model's precision
    }
    m.llm->eval();
    return m;
  });
}

void save_vlm(const fs::path& dir, VlmModel& m, const llm::LoraOptions* lora) {
  ensure_output_dir(dir);
  std::map<std::string, at::Tensor> state;
  for (const auto& p : m.projector->named_parameters()) state[p.key()] = p.value().detach().to(at::kCPU).contiguous();
  checkpoint::write_safetensors(
      dir / kProjectorFile, state,
      {{"format", "ragruss.projector"}, {"format_version", "1"}, {"type", m.spec.projector.type}});
  if (lora) {
    llm::save_lora(m.llm, *lora, dir / kAdapterDir, fs::absolute(m.llm_dir).string());
    m.spec.adapter = kAdapterDir;
  }
  m.spec.llm = fs::absolute(m.llm_dir).lexically_normal().string();
  config::write_yaml(dir / kVlmSpecFile, config::to_yaml(m.spec));
}

}  // namespace ragruss::vlm
