// Answers: greedy multi-turn generation, parsing, and `ragruss eval-answers`.
#include "ragruss/vlm/answers.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <map>
#include <set>

#include "data.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/progress.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/features/features.h"
#include "ragruss/llm/llama.h"
#include "ragruss/vlm/steps.h"
#include "ragruss/vlm/vlm.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::vlm {

std::string normalize_answer(const std::string& text) {
  std::size_t b = 0, e = text.size();
  while (b < e && std::isspace(static_cast<unsigned char>(text[b]))) ++b;
  while (e > b && std::isspace(static_cast<unsigned char>(text[e - 1]))) --e;
  if (e > b && text[e - 1] == '.') --e;
  return text.substr(b, e - b);
}

int parse_stage(const std::string& text, const workflow::Workflow& wf) { return wf.find_stage(normalize_answer(text)); }

int parse_api(const std::string& text, const workflow::Workflow& wf) { return wf.api_index(normalize_answer(text)); }

namespace {

double ms_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t).count();
}

// Greedy tokens until EOS (not fed) or `max` tokens; logits (1, T, V) of the last forward.
std::vector<std::int64_t> decode_greedy(VlmModel& m, at::Tensor logits, llm::KvCache& cache, std::int64_t max) {
  std::vector<std::int64_t> out;
  const std::int64_t eos = m.llm->config().eos_token_id;
  const std::int64_t limit = m.llm->config().max_position_embeddings;
  while (static_cast<std::int64_t>(out.size()) < max && cache.length() < limit) {
    // Only ids the tokenizer has: a model may hold more embedding rows than its vocabulary.
    const std::int64_t pieces = std::min<std::int64_t>(m.tokenizer->vocab_size(), logits.size(-1));
    const std::int64_t next =
        logits.select(1, logits.size(1) - 1).narrow(-1, 0, pieces).argmax(-1).item<std::int64_t>();
    if (next == eos) break;
    out.push_back(next);
    logits = m.llm->forward(torch::tensor({next}, torch::kLong).view({1, 1}).to(m.llm->device()), {}, &cache);
  }
  return out;
}

// Greedy over the tokens that continue one of `options` (ids without EOS); stops on EOS (not fed),
// which is allowed only where an option ends, so the result is exactly one of the options.
std::vector<std::int64_t> decode_choice(VlmModel& m, at::Tensor logits, llm::KvCache& cache,
                                        const std::vector<std::vector<std::int64_t>>& options) {
  std::vector<std::int64_t> out;
  const std::int64_t eos = m.llm->config().eos_token_id;
  const std::int64_t limit = m.llm->config().max_position_embeddings;
  std::vector<std::size_t> alive(options.size());
  for (std::size_t i = 0; i < alive.size(); ++i) alive[i] = i;
  for (std::size_t step = 0;; ++step) {
    std::vector<std::int64_t> allowed;
    for (auto i : alive) allowed.push_back(options[i].size() == step ? eos : options[i][step]);
    std::sort(allowed.begin(), allowed.end());
    allowed.erase(std::unique(allowed.begin(), allowed.end()), allowed.end());
    std::int64_t next = allowed.front();
    if (allowed.size() > 1) {
      const at::Tensor last = logits.select(1, logits.size(1) - 1).view({-1});
      const at::Tensor scores = last.index_select(0, torch::tensor(allowed, torch::kLong).to(last.device()));
      next = allowed[static_cast<std::size_t>(scores.argmax().item<std::int64_t>())];
    }
    if (next == eos) break;
    out.push_back(next);
    std::vector<std::size_t> still;
    for (auto i : alive)
      if (options[i].size() > step && options[i][step] == next) still.push_back(i);
    alive.swap(still);
    RAGRUSS_CHECK(cache.length() < limit, "generate: the answer exceeds the model's " << limit << " positions");
    logits = m.llm->forward(torch::tensor({next}, torch::kLong).view({1, 1}).to(m.llm->device()), {}, &cache);
  }
  return out;
}

}  // namespace

std::vector<TurnChoices> workflow_choices(const workflow::Workflow& wf, int previous_stage, bool same_motion_back) {
  RAGRUSS_CHECK(previous_stage >= 0 && previous_stage <= wf.stage_count(),
                "previous stage " << previous_stage << " is not a stage of the workflow (" << wf.stage_list() << ")");
  std::vector<TurnChoices> c(3);
  if (previous_stage == 0)
    for (int s = 1; s <= wf.stage_count(); ++s) c[0].push_back(wf.stage(s).name);
  else
    for (int s = previous_stage - 1; s <= std::min(previous_stage + 1, wf.stage_count()); ++s)
      if (s >= previous_stage || (same_motion_back && s >= 1 && wf.same_motion_as_next(s)))
        c[0].push_back(wf.stage(s).name);
  for (const auto& a : wf.apis()) c[2].push_back(a.name);
  return c;
}

std::int64_t PrefixCache::restore(const std::vector<std::int64_t>& ids, std::int64_t limit, llm::KvCache& cache) const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::int64_t n = 0;
  const auto max = std::min<std::int64_t>(limit, static_cast<std::int64_t>(std::min(ids.size(), ids_.size())));
  while (n < max && ids[static_cast<std::size_t>(n)] == ids_[static_cast<std::size_t>(n)]) ++n;
  if (n == 0) return 0;
  for (std::size_t l = 0; l < k_.size(); ++l)
    cache.append(static_cast<std::int64_t>(l), k_[l].narrow(2, 0, n), v_[l].narrow(2, 0, n));
  cache.append_mask(torch::ones({1, n}, torch::TensorOptions().dtype(torch::kLong).device(k_[0].device())));
  cache.advance(n);
  return n;
}

void PrefixCache::store(const std::vector<std::int64_t>& ids, std::int64_t length, const llm::KvCache& cache) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!ids_.empty() || length <= 0) return;
  ids_.assign(ids.begin(), ids.begin() + length);
  for (std::int64_t l = 0; l < cache.num_layers(); ++l) {
    const auto [k, v] = cache.layer(l);
    k_.push_back(k.narrow(2, 0, length).clone());
    v_.push_back(v.narrow(2, 0, length).clone());
  }
}

bool PrefixCache::empty() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return ids_.empty();
}

std::int64_t PrefixCache::length() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<std::int64_t>(ids_.size());
}

at::Tensor ProjectedFrameCache::project(VlmModel& m, const std::vector<std::int64_t>& ids, const at::Tensor& patches,
                                        std::int64_t* hits) {
  c10::InferenceMode guard;
  RAGRUSS_CHECK(patches.dim() == 3 && patches.size(0) == static_cast<std::int64_t>(ids.size()),
                "projected frame cache: " << ids.size() << " frame ids for patch tokens of shape " << patches.sizes());
  std::vector<at::Tensor> rows(ids.size());
  std::vector<std::int64_t> missing;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (std::size_t i = 0; i < ids.size(); ++i) {
      const auto it = ids[i] >= 0 ? held_.find(ids[i]) : held_.end();
      if (it == held_.end()) {
        missing.push_back(static_cast<std::int64_t>(i));
        continue;
      }
      rows[i] = it->second.first;
      order_.splice(order_.begin(), order_, it->second.second);
      ++hits_;
    }
  }
  if (hits) *hits = static_cast<std::int64_t>(ids.size() - missing.size());
  // Query frames (id < 0) in one batch; every database frame alone, so its tokens are the same bits
  // whether it is projected now or came from the cache (whichever thread filled it, whenever).
  std::vector<std::int64_t> query;
  for (auto i : missing)
    if (ids[static_cast<std::size_t>(i)] < 0) query.push_back(i);
  if (!query.empty()) {
    const at::Tensor projected = m.project(patches.index_select(0, torch::tensor(query, torch::kLong)));
    for (std::size_t j = 0; j < query.size(); ++j)
      rows[static_cast<std::size_t>(query[j])] = projected[static_cast<std::int64_t>(j)];
  }
  for (auto i : missing) {
    const auto r = static_cast<std::size_t>(i);
    if (ids[r] < 0) continue;
    rows[r] = m.project(patches.narrow(0, i, 1))[0];
    std::lock_guard<std::mutex> lock(mutex_);
    ++misses_;
    if (capacity_ == 0 || held_.count(ids[r])) continue;
    order_.push_front(ids[r]);
    held_.emplace(ids[r], std::make_pair(rows[r], order_.begin()));
    if (held_.size() > capacity_) {
      held_.erase(order_.back());
      order_.pop_back();
    }
  }
  return torch::stack(rows);
}

void ProjectedFrameCache::clear() {
  std::lock_guard<std::mutex> lock(mutex_);
  held_.clear();
  order_.clear();
}

std::size_t ProjectedFrameCache::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return held_.size();
}

std::uint64_t ProjectedFrameCache::hits() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return hits_;
}

std::uint64_t ProjectedFrameCache::misses() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return misses_;
}

DecodingChoices decoding_choices(const workflow::Workflow& wf, Decoding decoding, int previous_stage) {
  DecodingChoices c;
  if (decoding == Decoding::free) return c;
  c.turns = workflow_choices(wf, previous_stage, decoding == Decoding::consistent_back);
  if (decoding == Decoding::consistent || decoding == Decoding::consistent_back) c.consistent_with = &wf;
  return c;
}

GeneratedTurns generate_answers(VlmModel& m, const workflow::Workflow& wf, const nlohmann::ordered_json& conversations,
                                const at::Tensor& visual, std::int64_t max_new_tokens, PrefixCache* prefix,
                                Decoding decoding, int previous_stage) {
  const DecodingChoices c = decoding_choices(wf, decoding, previous_stage);
  return generate_turns_projected(m, conversations, visual, max_new_tokens, prefix, c.choices(), c.consistent_with);
}

GeneratedTurns generate_turns(VlmModel& m, const nlohmann::ordered_json& conversations, const at::Tensor& patches,
                              std::int64_t max_new_tokens, PrefixCache* prefix, const std::vector<TurnChoices>* choices,
                              const workflow::Workflow* consistent_with) {
  c10::InferenceMode guard;
  // Frames are projected only for a prompt with image slots (all of them sit in the first turn).
  const bool images = !conversations.empty() && conversations[0].at("value").get<std::string>().find(
                                                    m.spec.conversation.image_placeholder) != std::string::npos;
  const auto start = std::chrono::steady_clock::now();
  const at::Tensor visual = images && patches.defined() ? m.project(patches) : at::Tensor();
  const double project_ms = ms_since(start);
  auto out = generate_turns_projected(m, conversations, visual, max_new_tokens, prefix, choices, consistent_with);
  out.prefill_ms += project_ms;  // as before the frames could come projected: prefill includes the projection
  return out;
}

GeneratedTurns generate_turns_projected(VlmModel& m, const nlohmann::ordered_json& conversations,
                                        const at::Tensor& visual, std::int64_t max_new_tokens, PrefixCache* prefix,
                                        const std::vector<TurnChoices>* choices,
                                        const workflow::Workflow* consistent_with) {
  c10::InferenceMode guard;
  GeneratedTurns out;
  const auto& t = m.spec.conversation;
  std::vector<std::string> questions;
  for (std::size_t i = 0; i < conversations.size(); i += 2)
    questions.push_back(conversations[i].at("value").get<std::string>());
  RAGRUSS_CHECK(!questions.empty(), "generate: no human turn");
  for (std::size_t q = 1; q < questions.size(); ++q)
    RAGRUSS_CHECK(questions[q].find(t.image_placeholder) == std::string::npos,
                  "generate: images are supported in the first human turn only (turn " << 2 * q + 1 << ")");
  llm::KvCache cache = m.llm->make_cache();
  // First turn: the generation prompt "... USER: q1 ASSISTANT:" with the frames spliced in.
  auto start = std::chrono::steady_clock::now();
  const nlohmann::ordered_json first =
      nlohmann::ordered_json::array({{{"from", "human"}, {"value", questions[0]}}, {{"from", "gpt"}, {"value", ""}}});
  const auto conv = m.tokenize(first);
  const auto seq = m.splice_projected(conv, conv.image_positions.empty() ? at::Tensor() : visual);
  out.prompt_tokens = seq.embeds.size(0);
  RAGRUSS_CHECK(out.prompt_tokens < m.llm->config().max_position_embeddings,
                "generate: the prompt has " << out.prompt_tokens << " positions, the model takes "
                                            << m.llm->config().max_position_embeddings);
  std::int64_t reused = 0;
  if (prefix) {
    // The text before the first image is the same for every prompt of one layout.
    const std::int64_t text = conv.image_positions.empty() ? static_cast<std::int64_t>(conv.input_ids.size()) - 1
                                                           : conv.image_positions.front();
    reused = out.reused_tokens = prefix->restore(conv.input_ids, text, cache);
    if (reused == 0 && prefix->empty() && text > 0) {
      m.llm->forward_embeds(seq.embeds.narrow(0, 0, text).unsqueeze(0), {}, &cache);
      prefix->store(conv.input_ids, text, cache);
      reused = text;
    }
  }
  at::Tensor logits =
      m.llm->forward_embeds(seq.embeds.narrow(0, reused, out.prompt_tokens - reused).unsqueeze(0), {}, &cache);
  out.prefill_ms += ms_since(start);
  for (std::size_t q = 0; q < questions.size(); ++q) {
    if (q > 0) {
      // "</s>" closes the previous answer, then "USER: q ASSISTANT:" as the template renders it
      // after a special token (no dummy prefix), exactly as tokenize_conversation encodes it.
      start = std::chrono::steady_clock::now();
      std::vector<std::int64_t> ids{m.llm->config().eos_token_id};
      const auto more =
          m.tokenizer->encode_continuation(t.user_role + ": " + questions[q] + t.sep + t.assistant_role + ":");
      ids.insert(ids.end(), more.begin(), more.end());
      RAGRUSS_CHECK(
          cache.length() + static_cast<std::int64_t>(ids.size()) < m.llm->config().max_position_embeddings,
          "generate: the conversation exceeds the model's " << m.llm->config().max_position_embeddings << " positions");
      logits = m.llm->forward(torch::tensor(ids, torch::kLong).view({1, -1}).to(m.llm->device()), {}, &cache);
      out.prefill_ms += ms_since(start);
    }
    start = std::chrono::steady_clock::now();
    const TurnChoices* allowed = choices && q < choices->size() && !(*choices)[q].empty() ? &(*choices)[q] : nullptr;
    TurnChoices of_stage;  // consistent_with: the answered stage's explanation (turn 1) or next API (turn 2)
    if (consistent_with && (q == 1 || q == 2)) {
      if (const int s = parse_stage(out.texts.at(0), *consistent_with); s > 0) {
        const auto& st = consistent_with->stage(s);
        of_stage = {q == 1 ? st.explanation : st.next_api};
        allowed = &of_stage;
      }
    }
    std::vector<std::int64_t> ids;
    if (allowed) {
      std::vector<std::vector<std::int64_t>> options;
      for (const auto& text : *allowed)
        options.push_back(m.tokenizer->encode_plain(text));  // as the answers were tuned
      ids = decode_choice(m, logits, cache, options);
    } else {
      ids = decode_greedy(m, logits, cache, max_new_tokens);
    }
    out.decode_ms += ms_since(start);
    out.texts.push_back(m.tokenizer->decode(ids));
    out.tokens.push_back(std::move(ids));
  }
  return out;
}

namespace {

struct Tally {
  std::int64_t n = 0, stage = 0, explanation = 0, api = 0, invalid = 0;
  nlohmann::json to_json() const {
    const double d = n ? static_cast<double>(n) : 1.0;
    return {{"samples", n},
            {"stage", stage / d},
            {"explanation", explanation / d},
            {"next_api", api / d},
            {"invalid", invalid / d}};
  }
};

// The answers against the prompt's top-1 retrieved context (rows with k >= 1), over samples: how often
// the stage answer is the context's stage, and how often it is right when the context is right and
// when it is wrong. The question this answers is whether the model adds to retrieval or copies it.
struct ContextTally {
  std::int64_t n = 0, follows = 0, context_right = 0, right_when_context_right = 0, right_when_context_wrong = 0;
  void add(int answer, int context, int truth) {
    ++n;
    follows += answer == context;
    if (context == truth) {
      ++context_right;
      right_when_context_right += answer == truth;
    } else {
      right_when_context_wrong += answer == truth;
    }
  }
  nlohmann::json to_json() const {
    const auto share = [](std::int64_t a, std::int64_t b) { return b ? static_cast<double>(a) / b : 0.0; };
    const std::int64_t context_wrong = n - context_right;
    return {{"samples", n},
            {"follows", share(follows, n)},
            {"context_right", {{"samples", context_right}, {"stage", share(right_when_context_right, context_right)}}},
            {"context_wrong", {{"samples", context_wrong}, {"stage", share(right_when_context_wrong, context_wrong)}}}};
  }
};

std::string pct(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", 100.0 * x);
  return buf;
}

}  // namespace

nlohmann::json run_eval_answers(const EvalAnswersRequest& r) {
  const EvalAnswersOptions& o = r.options;
  RAGRUSS_CHECK(!o.k.empty(), "k: expected at least one context count");
  RAGRUSS_CHECK(!o.decodings.empty(), "decodings: expected at least one of free, constrained, consistent");
  for (const auto& d : o.decodings) with_context("decodings", [&] { parse_decoding(d); });
  RunManifest manifest("eval-answers", r.out_dir, 0);
  manifest.write_config(config::to_yaml(o));
  const auto wf = dataset_workflow(r.dataset_dir, r.workflow_file);
  // A test window on the first frame of a stage whose training labels the dataset's recipe held back
  // (label_delay_steps) is scored against the rules, which the model was trained not to answer there:
  // the report also gives the accuracy without those windows.
  const dataset::Recipe recipe = dataset::load_dataset_recipe(r.dataset_dir);
  std::set<int> delayed;
  for (int st = 1; st <= wf.stage_count(); ++st)
    if (dataset::on_delayed_entry(recipe, wf, st, 0)) delayed.insert(st);
  VlmModel m = load_vlm(r.model_dir, o.llm);
  const auto f = features::FeatureFile::open(r.features_file);
  RAGRUSS_CHECK(f.encoder_id() == m.spec.encoder_id, r.features_file.string()
                                                         << ": features come from another encoder than the model "
                                                         << r.model_dir.string() << " was trained on");
  const std::string task = dataset::task_description(wf, m.spec.prompt);
  const fs::path test_file = r.dataset_dir / "c_test.jsonl";
  const auto all = dataset::read_conversations(test_file);
  RAGRUSS_CHECK(!all.empty(), test_file.string() << ": no test samples");
  std::vector<nlohmann::ordered_json> samples;
  const auto true_stage_of = [&](const nlohmann::ordered_json& s) {
    return wf.stage_number(s["conversations"][1]["value"].get<std::string>());
  };
  std::vector<std::int64_t> chosen;
  std::string chosen_how = "evenly spaced over " + std::to_string(all.size());
  if (o.sampling == "per_stage" && o.max_samples > 0) {
    std::map<int, std::vector<std::int64_t>> by_stage;
    for (std::size_t i = 0; i < all.size(); ++i)
      by_stage[true_stage_of(all[i])].push_back(static_cast<std::int64_t>(i));
    const std::int64_t per = std::max<std::int64_t>(1, o.max_samples / static_cast<std::int64_t>(by_stage.size()));
    for (const auto& [stage, rows] : by_stage)
      for (auto j : even_subset(static_cast<std::int64_t>(rows.size()), per))
        chosen.push_back(rows[static_cast<std::size_t>(j)]);
    std::sort(chosen.begin(), chosen.end());
    chosen_how = "up to " + std::to_string(per) + " per stage, evenly spaced within each stage, of " +
                 std::to_string(all.size());
  } else {
    chosen = even_subset(static_cast<std::int64_t>(all.size()), o.max_samples);
  }
  for (auto i : chosen) samples.push_back(all[static_cast<std::size_t>(i)]);
  const int present = static_cast<int>(samples[0]["contexts"].size());
  // Each sample's first context's stage (0: no context), compared with the answer in the
  // "top1_context" block: a workflow stage.
  std::vector<int> first_context_stage;
  for (const auto& s : samples) {
    first_context_stage.push_back(0);
    if (!s.contains("contexts") || !s["contexts"].is_array() || s["contexts"].empty()) continue;
    const auto& c = s["contexts"][0];
    if (c.is_object() && c.contains("stage") && c["stage"].is_string())
      first_context_stage.back() = wf.find_stage(c["stage"].get<std::string>());
    RAGRUSS_CHECK(first_context_stage.back() > 0, test_file.string()
                                                      << ": sample " << s.value("id", std::string("?"))
                                                      << ": contexts[0].stage: expected one of the workflow's stages ("
                                                      << wf.stage_list() << ")");
  }
  for (int k : o.k)
    RAGRUSS_CHECK(k >= 0 && k <= present, "k: " << k << " contexts asked for, " << test_file.string() << " holds "
                                                << present << " per sample"
                                                << (present == 0 ? " (run ragruss icl first)" : ""));
  std::vector<std::int64_t> frames;
  for (const auto& s : samples) {
    const auto p = dataset::build_prompt(s, present, "", m.spec.prompt);
    frames.insert(frames.end(), p.frames.begin(), p.frames.end());
  }
  for (auto id : frames)
    RAGRUSS_CHECK(id >= 0 && id < f.frames(), test_file.string()
                                                  << ": frame " << id << " is not in " << r.features_file.string());
  const PatchCache patches(f, frames);

  nlohmann::json result{{"format", "ragruss.answers"},
                        {"format_version", 1},
                        {"samples", samples.size()},
                        {"model", fs::absolute(r.model_dir).string()},
                        {"k", nlohmann::json::object()}};
  std::string log;
  // Rows: (label, k, decoding) in the order of `decodings`; "<k>" for free, "<k>+<decoding>" otherwise.
  struct Row {
    std::string label;
    int k;
    Decoding decoding;
  };
  std::vector<Row> rows;
  for (const auto& name : o.decodings)
    for (int k : o.k) {
      const Decoding d = parse_decoding(name);
      rows.push_back({std::to_string(k) + (d == Decoding::free ? "" : "+" + name), k, d});
    }
  Progress progress("eval-answers", samples.size() * rows.size(), "prompts");
  double prefill_ms = 0.0, decode_ms = 0.0;
  for (const auto& row : rows) {
    const int k = row.k;
    std::map<int, Tally> per_stage, per_stage_away;  // away: without the windows on a delayed stage's entry
    Tally total;
    std::int64_t entries = 0;
    ContextTally against_context;
    for (std::size_t si = 0; si < samples.size(); ++si) {
      const auto& s = samples[si];
      const auto p = dataset::build_prompt(s, k, task, m.spec.prompt);
      const DecodingChoices c =
          decoding_choices(wf, row.decoding, wf.find_stage(s.value("previous_stage", std::string())));
      const auto gen = generate_turns(m, p.conversations, patches.get(p.frames), o.max_new_tokens, nullptr, c.choices(),
                                      c.consistent_with);
      prefill_ms += gen.prefill_ms;
      decode_ms += gen.decode_ms;
      const int true_stage = true_stage_of(s);
      const std::string true_expl = s["conversations"][3]["value"], true_api = s["conversations"][5]["value"];
      const int stage = parse_stage(gen.texts.at(0), wf);
      const int api = gen.texts.size() > 2 ? parse_api(gen.texts[2], wf) : -1;
      const int context_stage = k > 0 ? first_context_stage[si] : 0;
      if (k > 0) against_context.add(stage, context_stage, true_stage);
      const bool entry =
          dataset::on_delayed_entry(recipe, wf, true_stage, wf.find_stage(s.value("previous_stage", std::string())));
      entries += entry;
      std::vector<Tally*> tallies = {&per_stage[true_stage], &total};
      if (!entry) tallies.push_back(&per_stage_away[true_stage]);
      for (Tally* x : tallies) {
        ++x->n;
        x->stage += stage == true_stage;
        x->explanation += gen.texts.size() > 1 && normalize_answer(gen.texts[1]) == normalize_answer(true_expl);
        x->api += api >= 0 && wf.apis()[static_cast<std::size_t>(api)].name == normalize_answer(true_api);
        x->invalid += stage == 0 || api < 0;
      }
      nlohmann::json line{{"id", s["id"]},
                          {"k", k},
                          {"decoding", decoding_name(row.decoding)},
                          {"subject", s["subject"]},
                          {"stage", s["stage"]},
                          {"answers", gen.texts},
                          {"parsed_stage", stage ? wf.stage(stage).name : ""},
                          {"parsed_api", api >= 0 ? wf.apis()[static_cast<std::size_t>(api)].name : ""},
                          {"top1_context_stage", k > 0 ? wf.stage(context_stage).name : ""},
                          {"prompt_tokens", gen.prompt_tokens},
                          {"prefill_ms", gen.prefill_ms},
                          {"decode_ms", gen.decode_ms}};
      log += line.dump() + "\n";
      progress.tick();
    }
    nlohmann::json block{
        {"average", nlohmann::json::object()}, {"per_stage", nlohmann::json::object()}, {"overall", total.to_json()}};
    double sum[4] = {0, 0, 0, 0};
    int stages = 0;
    for (const auto& [s, t] : per_stage) {
      const auto j = t.to_json();
      block["per_stage"][wf.stage(s).name] = j;
      sum[0] += j["stage"].get<double>();
      sum[1] += j["explanation"].get<double>();
      sum[2] += j["next_api"].get<double>();
      sum[3] += j["invalid"].get<double>();
      ++stages;
    }
    block["average"] = {{"stage", sum[0] / stages},
                        {"explanation", sum[1] / stages},
                        {"next_api", sum[2] / stages},
                        {"invalid", sum[3] / stages}};
    if (k > 0) block["top1_context"] = against_context.to_json();
    if (!delayed.empty()) {
      double away[2] = {0, 0};
      for (const auto& [s, t] : per_stage_away) {
        const auto j = t.to_json();
        away[0] += j["stage"].get<double>();
        away[1] += j["next_api"].get<double>();
      }
      const double n = per_stage_away.empty() ? 1.0 : static_cast<double>(per_stage_away.size());
      block["away_from_delayed_entries"] = {{"excluded", entries}, {"stage", away[0] / n}, {"next_api", away[1] / n}};
    }
    result["k"][row.label] = block;
  }
  progress.finish();
  const double prompts = static_cast<double>(samples.size() * rows.size());
  result["latency_ms"] = {{"prefill", prefill_ms / prompts}, {"decode", decode_ms / prompts}};

  // answers.md: one table per k (stage / explanation / next-API accuracy and invalid share, %).
  std::string md = "# Open-loop answers on the test subjects' dataset-C windows\n\n";
  md += std::to_string(samples.size()) + " samples (" + chosen_how +
        "); accuracy in %, macro average over stages; invalid = stage or API not a workflow name. "
        "\"+constrained\": stage and API decoded over the workflow's allowed answers only (the stage after the "
        "previous one: the same or the next); \"+consistent\": constrained, and the explanation and next API are "
        "the ones the workflow gives the answered stage; \"+consistent-back\": consistent, and the stage may also "
        "step back to the one before the previous where the two move the probe alike.\n\n";
  md += "| k | stage | explanation | next API | invalid |\n|---|---|---|---|---|\n";
  for (const auto& row : rows) {
    const auto& a = result["k"][row.label]["average"];
    md += "| " + row.label + " | " + pct(a["stage"]) + " | " + pct(a["explanation"]) + " | " + pct(a["next_api"]) +
          " | " + pct(a["invalid"]) + " |\n";
  }
  if (!delayed.empty()) {
    std::string names;
    for (int s : delayed) names += (names.empty() ? "" : ", ") + wf.stage(s).name;
    md += "\nThe dataset's training labels hold back the entry of " + names +
          " (label_delay_steps): on a window on such a stage's first frame the model was trained to answer the "
          "stage before, and the rules score that wrong. Without those test windows (macro average over stages):\n\n"
          "| k | stage | next API | windows left out |\n|---|---|---|---|\n";
    for (const auto& row : rows) {
      const auto& a = result["k"][row.label]["away_from_delayed_entries"];
      md += "| " + row.label + " | " + pct(a["stage"]) + " | " + pct(a["next_api"]) + " | " +
            std::to_string(a["excluded"].get<std::int64_t>()) + " |\n";
    }
  }
  bool any_context = false;
  for (const auto& row : rows) any_context = any_context || row.k > 0;
  if (any_context) {
    md +=
        "\nAgainst the top-1 retrieved context (over samples, not stages): how often the stage answer is the "
        "context's stage, and the stage accuracy when that context's stage is right and when it is wrong. A model "
        "that only copies its first context follows it 100 % of the time and is never right when it is wrong.\n\n"
        "| k | follows top-1 | top-1 right: samples | stage | top-1 wrong: samples | stage |\n"
        "|---|---|---|---|---|---|\n";
    for (const auto& row : rows) {
      if (row.k == 0) continue;
      const auto& c = result["k"][row.label]["top1_context"];
      md += "| " + row.label + " | " + pct(c["follows"]) + " | " +
            std::to_string(c["context_right"]["samples"].get<std::int64_t>()) + " | " +
            pct(c["context_right"]["stage"]) + " | " +
            std::to_string(c["context_wrong"]["samples"].get<std::int64_t>()) + " | " +
            pct(c["context_wrong"]["stage"]) + " |\n";
    }
  }
  for (const auto& row : rows) {
    md += "\n## k = " + row.label +
          "\n\n| stage | samples | stage | explanation | next API | invalid |\n|---|---|---|---|---|---|\n";
    for (const auto& [name, j] : result["k"][row.label]["per_stage"].items())
      md += "| " + name + " | " + std::to_string(j["samples"].get<std::int64_t>()) + " | " + pct(j["stage"]) + " | " +
            pct(j["explanation"]) + " | " + pct(j["next_api"]) + " | " + pct(j["invalid"]) + " |\n";
  }
  write_file_atomic(r.out_dir / "generations.jsonl", log);
  write_file_atomic(r.out_dir / "answers.json", result.dump(2) + "\n");
  write_file_atomic(r.out_dir / "answers.md", md);
  manifest.add_input(test_file);
  manifest.add_input(r.features_file);
  manifest.add_input(r.model_dir);
  for (const char* f2 : {"answers.json", "answers.md", "generations.jsonl"}) manifest.add_output(r.out_dir / f2);
  manifest.info() = result["k"];
  manifest.finish();
  return result;
}

}  // namespace ragruss::vlm
