// Loading a bundle and answering one query (what `ask`, `ask --serve` and the closed loop call).
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <unordered_map>

#include "contexts.h"
#include "ragruss/bundle/bundle.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/dataset/prompt.h"
#include "ragruss/h5/h5.h"
#include "ragruss/llm/lora.h"
#include "ragruss/rag/database.h"
#include "ragruss/rag/retriever.h"
#include "ragruss/rag/steps.h"
#include "ragruss/rag/train_retriever.h"
#include "ragruss/vision/encoder.h"
#include "ragruss/vlm/answers.h"
#include "ragruss/vlm/vlm.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::bundle {

nlohmann::json Answer::work_json() const {
  return {{"contexts", contexts},
          {"timing_ms",
           {{"encode", encode_ms},
            {"retrieve", retrieve_ms},
            {"project", project_ms},
            {"prefill", prefill_ms},
            {"decode", decode_ms}}},
          {"prompt_tokens", prompt_tokens},
          {"reused_tokens", reused_tokens},
          {"cached_frames", cached_frames}};
}

nlohmann::json Answer::to_json(const workflow::Workflow& wf) const {
  nlohmann::json j{{"stage", stage > 0 ? wf.stage(stage).name : ""},
                   {"stage_number", stage},
                   {"next_api", api >= 0 ? wf.apis()[static_cast<std::size_t>(api)].name : ""},
                   {"valid", stage > 0 && api >= 0}};
  j.update(work_json());
  if (!texts.empty()) {
    j["answers"] = texts;
    j["explanation"] = texts.size() > 1 ? vlm::normalize_answer(texts[1]) : "";
  } else if (stage > 0) {
    j["explanation"] = wf.stage(stage).explanation;
  }
  return j;
}

struct Assistant::Impl {
  fs::path dir;
  nlohmann::json manifest;
  std::unique_ptr<workflow::Workflow> wf;
  AskSpec ask;
  std::unique_ptr<vision::VisionEncoder> encoder;
  rag::ResMlp retriever{nullptr};
  rag::ContextDatabase db;
  at::Tensor stage_table;      // (S + 1, E) float32
  at::Tensor context_patches;  // (F, P, D) float32
  std::unordered_map<std::int64_t, std::int64_t> patch_row;
  vlm::VlmModel model;
  std::string task;
  int rows = 224, cols = 224;
  bool use_prefix_cache = true;
  vlm::PrefixCache prefix;
  bool use_frame_cache = true;
  vlm::ProjectedFrameCache frames;
};

Assistant::Assistant(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Assistant::Assistant(Assistant&&) noexcept = default;
Assistant::~Assistant() = default;
const workflow::Workflow& Assistant::workflow() const { return *impl_->wf; }
void Assistant::set_prefix_cache(bool enabled) { impl_->use_prefix_cache = enabled; }
void Assistant::set_frame_cache(bool enabled) {
  impl_->use_frame_cache = enabled;
  impl_->frames.clear();
}
const nlohmann::json& Assistant::manifest() const { return impl_->manifest; }
int Assistant::image_rows() const { return impl_->rows; }
int Assistant::window_frames() const { return impl_->ask.window_frames; }
int Assistant::image_cols() const { return impl_->cols; }

Assistant Assistant::load(const fs::path& dir, const llm::LlamaLoadOptions& options) {
  auto impl = std::make_unique<Impl>();
  impl->manifest = verify_bundle(dir);  // before anything in it is used
  with_context("loading bundle " + dir.string(), [&] {
    impl->dir = dir;
    impl->wf = std::make_unique<workflow::Workflow>(workflow::Workflow::load(dir / "workflow.yaml"));
    config::read(config::load_file(dir / "ask.yaml"), impl->ask);
    impl->encoder =
        std::make_unique<vision::VisionEncoder>(vision::VisionEncoder::load(dir / "encoder", impl->ask.encoder));
    impl->rows = impl->cols = static_cast<int>(impl->encoder->config().image_size);
    impl->retriever = rag::load_retriever(dir / "retriever");
    impl->db = read_contexts(dir / "database" / "contexts.h5");
    impl->stage_table = rag::stage_embedding_table(*impl->wf);
    auto f = h5::File::open(dir / "database" / "context_patches.h5");
    f.require_format("ragruss.context_patches", 1);
    std::vector<std::uint64_t> shape;
    const auto ids = f.read<std::int64_t>("frame_id", &shape);
    auto pd = f.open_dataset("patches");
    const auto& ps = pd.shape();
    RAGRUSS_CHECK(ps.size() == 3 && ps[0] == ids.size(), "database/context_patches.h5: patches: expected (F, P, D)");
    impl->context_patches = torch::empty(
        {static_cast<std::int64_t>(ps[0]), static_cast<std::int64_t>(ps[1]), static_cast<std::int64_t>(ps[2])});
    if (ps[0]) pd.read_rows(0, ps[0], impl->context_patches.data_ptr<float>());
    for (std::size_t i = 0; i < ids.size(); ++i) impl->patch_row[ids[i]] = static_cast<std::int64_t>(i);
    if (impl->manifest["llm"]["packaging"] == "adapter") {
      // The base (verified above) with the adapter merged in fp32, as a "merged" export does it.
      llm::LlamaLoadOptions fp32 = options;
      fp32.precision = "fp32";
      impl->model = vlm::load_vlm(dir / "vlm", fp32);
      llm::merge_lora(impl->model.llm);
      impl->model.llm->set_precision(llm::resolve_precision(options));
      impl->model.llm->eval();
    } else {
      impl->model = vlm::load_vlm(dir / "vlm", options);
    }
    RAGRUSS_CHECK(impl->model.spec.projector.input_dim == impl->encoder->config().hidden_size,
                  "vlm/vlm.yaml: the projector takes width " << impl->model.spec.projector.input_dim
                                                             << ", the encoder gives "
                                                             << impl->encoder->config().hidden_size);
    impl->task = dataset::task_description(*impl->wf, impl->model.spec.prompt);
  });
  return Assistant(std::move(impl));
}

namespace {

double ms_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t).count();
}

}  // namespace

namespace {

// The rank of the first context naming the stage that most of `stages` (in rank order) name; a tie
// goes to the stage ranked first.
std::size_t majority_rank(const std::vector<int>& stages) {
  std::size_t best = 0;
  std::ptrdiff_t best_count = 0;
  for (std::size_t i = 0; i < stages.size(); ++i) {
    const auto here = stages.begin() + static_cast<std::ptrdiff_t>(i);
    if (std::find(stages.begin(), here, stages[i]) != here) continue;  // counted at its first rank
    const std::ptrdiff_t count = std::count(stages.begin(), stages.end(), stages[i]);
    if (count > best_count) {
      best = i;
      best_count = count;
    }
  }
  return best;
}

}  // namespace

Answer Assistant::ask(const at::Tensor& current, const at::Tensor& previous, int previous_stage, int k, Mode mode,
                      std::int64_t max_new_tokens, vlm::Decoding decoding) const {
  Impl& im = *impl_;  // read-only here; the modules hold no per-call state
  const auto& wf = *im.wf;
  for (const auto* img : {&current, &previous})
    RAGRUSS_CHECK(
        img->defined() && img->dim() == 2 && img->scalar_type() == at::kByte && img->size(0) == im.rows &&
            img->size(1) == im.cols,
        "image: expected a " << im.rows << " x " << im.cols << " 8-bit grayscale frame, got "
                             << (img->defined() ? img->sizes() : at::IntArrayRef{}) << " "
                             << (img->defined() ? std::string(c10::toString(img->scalar_type())) : std::string()));
  RAGRUSS_CHECK(previous_stage >= 0 && previous_stage <= wf.stage_count(),
                "previous stage " << previous_stage << " is not a stage of the workflow (" << wf.stage_list() << ")");
  if (mode == Mode::vlm_only) k = 0;
  if (mode == Mode::rag_only) k = std::max(k, 1);
  RAGRUSS_CHECK(k >= 0 && k <= std::min<std::int64_t>(16, im.db.size()), "k = " << k << " is out of range [0, 16]");
  c10::InferenceMode guard;
  Answer a;
  auto t = std::chrono::steady_clock::now();
  const auto enc = im.encoder->encode_images({previous, current}, im.ask.encoder.layer);  // rows: I_{t-D}, I_t
  a.encode_ms = ms_since(t);
  std::vector<nlohmann::ordered_json> contexts;
  if (k > 0) {
    t = std::chrono::steady_clock::now();
    const at::Tensor input =
        rag::retriever_input(enc.cls.narrow(0, 1, 1), enc.cls.narrow(0, 0, 1),
                             torch::tensor({static_cast<std::int64_t>(previous_stage)}), im.stage_table);
    const at::Tensor q = im.retriever->forward(input);
    const auto top = im.ask.distinct_subjects ? im.db.search_distinct_subjects(q, k) : im.db.search(q, k);
    for (int j = 0; j < k; ++j) {
      const auto& item = im.db.item(top.indices[0][j].item<std::int64_t>());
      nlohmann::ordered_json c = nlohmann::ordered_json::parse(item.qa.dump());
      const double score = top.scores[0][j].item<float>();
      c["similarity"] = score;
      a.contexts.push_back({{"id", item.id}, {"subject", item.subject}, {"stage", c["stage"]}, {"similarity", score}});
      contexts.push_back(std::move(c));
    }
    a.retrieve_ms = ms_since(t);
  }
  if (mode == Mode::rag_only) {
    // The stage most of the k contexts name (ties to the one ranked first), and the next API of its
    // best-ranked context: with k = 1 or 2, the top-1 context's answers (the paper's RAG only).
    std::vector<int> stages;
    for (const auto& c : contexts) stages.push_back(wf.find_stage(c["stage"].get<std::string>()));
    const std::size_t chosen = majority_rank(stages);
    a.stage = stages[chosen];
    a.api = wf.api_index(contexts[chosen]["next_api"].get<std::string>());
    return a;
  }
  // The query as a dataset-C sample (previous frame first), its questions as the model was tuned.
  const std::string prev_name = previous_stage > 0 ? wf.stage(previous_stage).name : im.ask.no_previous_stage;
  const std::string& ph = im.model.spec.prompt.image_placeholder;
  nlohmann::ordered_json sample;
  sample["id"] = "ask";
  sample["image"] = nlohmann::ordered_json::array({"previous", "current"});
  sample["frames"] = nlohmann::ordered_json::array({-1, -2});
  sample["conversations"] = nlohmann::ordered_json::array(
      {{{"from", "human"},
        {"value", ph + "\n" + ph + "\n" + dataset::replace_all(im.ask.stage_question, "{previous_stage}", prev_name)}},
       {{"from", "gpt"}, {"value", ""}},
       {{"from", "human"}, {"value", dataset::replace_all(im.ask.explanation_question, "{previous_stage}", prev_name)}},
       {{"from", "gpt"}, {"value", ""}},
       {{"from", "human"}, {"value", dataset::replace_all(im.ask.api_question, "{previous_stage}", prev_name)}},
       {{"from", "gpt"}, {"value", ""}}});
  sample["contexts"] = nlohmann::ordered_json(contexts);
  const auto prompt = dataset::build_prompt(sample, k, im.task, im.model.spec.prompt);
  std::vector<at::Tensor> patches;
  for (auto id : prompt.frames) {
    if (id == -1 || id == -2) {
      patches.push_back(enc.patches[id == -1 ? 0 : 1]);
      continue;
    }
    const auto it = im.patch_row.find(id);
    RAGRUSS_CHECK(it != im.patch_row.end(), "database/context_patches.h5: no patch tokens for context frame " << id);
    patches.push_back(im.context_patches[it->second]);
  }
  // The contexts' frames come projected from the frame cache; the query's (ids -1, -2) never do.
  t = std::chrono::steady_clock::now();
  // Without the cache, the same projections (a capacity-0 cache keeps nothing): the same bits.
  vlm::ProjectedFrameCache uncached(0);
  const at::Tensor visual = (im.use_frame_cache ? im.frames : uncached)
                                .project(im.model, prompt.frames, torch::stack(patches), &a.cached_frames);
  a.project_ms = ms_since(t);
  auto gen = vlm::generate_answers(im.model, wf, prompt.conversations, visual, max_new_tokens,
                                   im.use_prefix_cache ? &im.prefix : nullptr, decoding, previous_stage);
  a.prompt_tokens = gen.prompt_tokens;
  a.reused_tokens = gen.reused_tokens;
  a.prefill_ms = gen.prefill_ms;
  a.decode_ms = gen.decode_ms;
  a.texts = gen.texts;
  a.stage = vlm::parse_stage(gen.texts.at(0), wf);
  a.api = gen.texts.size() > 2 ? vlm::parse_api(gen.texts[2], wf) : -1;
  return a;
}

}  // namespace ragruss::bundle
