// `ragruss icl`: dataset C's retrieved in-context examples.
#include <torch/torch.h>

#include <fstream>
#include <map>

#include "data.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/rng.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/dataset/prompt.h"
#include "ragruss/features/features.h"
#include "ragruss/rag/database.h"
#include "ragruss/rag/steps.h"
#include "ragruss/rag/train_retriever.h"
#include "ragruss/vlm/steps.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;

namespace ragruss::vlm {

void IclOptions::validate() const {
  RAGRUSS_CHECK(!train_k_mix.empty(), "train_k_mix: expected at least one k");
  for (int v : train_k_mix) RAGRUSS_CHECK(v >= 0 && v <= k, "train_k_mix: " << v << " is outside [0, k = " << k << "]");
}

namespace {

std::string jsonl(const std::vector<nlohmann::ordered_json>& samples) {
  std::string out;
  for (const auto& s : samples) out += s.dump() + "\n";
  return out;
}

// Row i of a split's dataset-C file is dataset-A entry i: checked, since contexts are looked up by it.
void check_rows(const std::vector<nlohmann::ordered_json>& samples, std::int64_t entries, const fs::path& file) {
  RAGRUSS_CHECK(static_cast<std::int64_t>(samples.size()) == entries, file.string() << ": " << samples.size()
                                                                                    << " samples, a.h5 has " << entries
                                                                                    << " entries (another dataset?)");
  for (std::size_t i = 0; i < samples.size(); ++i)
    RAGRUSS_CHECK(samples[i].value("entry", std::int64_t(-1)) == static_cast<std::int64_t>(i),
                  file.string() << ":" << i + 1 << ": entry: expected " << i);
}

// Moves the previous stage of the training samples drawn for it back by one (IclOptions::
// train_previous_lag) or, of the others in a stage s with wf.same_motion_as_next(s), forward by one
// (train_previous_lead: elsewhere a premature answer s + 1 has already turned, returned or rotated the probe, and a
// sample that answers s there would teach a retraction the probe cannot make): the sample's previous_stage and its
// human turns, and the stage-embedding columns of its retriever input (the last embedding_dim columns,
// retriever_input's layout). Only samples whose previous stage is their own stage move. Returns the modified inputs and
// counts the samples moved each way.
at::Tensor shift_previous_stages(std::vector<nlohmann::ordered_json>& samples, const at::Tensor& inputs,
                                 const workflow::Workflow& wf, const IclOptions& o, std::int64_t& lagged,
                                 std::int64_t& led) {
  if (o.train_previous_lag <= 0.0 && o.train_previous_lead <= 0.0) return inputs;
  at::Tensor out = inputs.clone();
  const std::int64_t e = wf.embedding_dim();
  for (std::size_t i = 0; i < samples.size(); ++i) {
    auto& s = samples[i];
    const int prev = wf.find_stage(s.value("previous_stage", std::string()));
    const int stage = wf.find_stage(s.value("stage", std::string()));
    if (stage != prev || prev < 1) continue;
    int to_stage = 0;
    if (prev >= 2 && o.train_previous_lag > 0.0 && Rng(o.seed, {0x6c6167ULL, i}).bernoulli(o.train_previous_lag))
      to_stage = prev - 1;
    else if (wf.same_motion_as_next(prev) && o.train_previous_lead > 0.0 &&
             Rng(o.seed, {0x6c656164ULL, i}).bernoulli(o.train_previous_lead))
      to_stage = prev + 1;
    if (to_stage == 0) continue;
    const std::string from = wf.stage(prev).name, to = wf.stage(to_stage).name;
    for (auto& turn : s["conversations"])
      if (turn.value("from", std::string()) == "human")
        turn["value"] = dataset::replace_all(turn["value"].get<std::string>(), from, to);
    s["previous_stage"] = to;
    s[to_stage < prev ? "previous_stage_lagged" : "previous_stage_led"] = true;
    const auto emb = wf.embedding(to_stage);
    out[static_cast<std::int64_t>(i)].narrow(0, out.size(1) - e, e).copy_(torch::tensor(emb));
    ++(to_stage < prev ? lagged : led);
  }
  return out;
}

}  // namespace

IclSummary run_icl(const IclRequest& r) {
  const IclOptions& o = r.options;
  o.validate();
  RunManifest manifest("icl", r.out_dir, o.seed);
  manifest.write_config(config::to_yaml(o));
  const auto wf = dataset_workflow(r.dataset_dir, r.workflow_file);
  const auto splits = rag::load_retriever_splits(r.dataset_dir, r.features_file, wf);
  const fs::path c_train_file = r.dataset_dir / "c_train.jsonl", c_test_file = r.dataset_dir / "c_test.jsonl";
  auto c_train = dataset::read_conversations(c_train_file);
  auto c_test = dataset::read_conversations(c_test_file);
  check_rows(c_train, splits.train.size(), c_train_file);
  check_rows(c_test, splits.test.size(), c_test_file);

  // A retriever and its database: its training entries of this dataset (extra training datasets'
  // entries have no frames in this dataset's frame store), each the dataset-C training row it is.
  struct Source {
    fs::path dir;
    rag::ContextDatabase db;
    std::vector<std::int64_t> entries;  // database row -> c_train row
    rag::ResMlp model{nullptr};
  };
  auto load_source = [&](const fs::path& dir) {
    rag::check_retriever_encoder(dir, r.features_file, splits.features_encoder_id);
    const auto full = rag::ContextDatabase::load(dir / "database");
    std::vector<std::int64_t> rows;
    std::vector<rag::ContextItem> items;
    Source src;
    src.dir = dir;
    for (std::int64_t i = 0; i < full.size(); ++i) {
      const auto& it = full.item(i);
      if (!it.source.empty()) continue;
      RAGRUSS_CHECK(it.id.rfind("train_", 0) == 0,
                    dir.string() << "/database: item " << i << " id " << it.id << " is not a training entry");
      const std::int64_t e = std::stoll(it.id.substr(6));
      RAGRUSS_CHECK(e >= 0 && e < static_cast<std::int64_t>(c_train.size()) &&
                        c_train[static_cast<std::size_t>(e)]["subject"] == it.subject,
                    dir.string() << "/database: item " << it.id << " does not match " << c_train_file.string()
                                 << " (a retriever of another dataset?)");
      rows.push_back(i);
      src.entries.push_back(e);
      items.push_back(it);
    }
    RAGRUSS_CHECK(static_cast<int>(items.size()) > o.k,
                  dir.string() << "/database: " << items.size() << " entries of this dataset, k = " << o.k);
    src.db = rag::ContextDatabase(full.embeddings().index_select(0, torch::tensor(rows, torch::kLong)), items);
    src.model = rag::load_retriever(dir);
    return src;
  };
  Source main_source = load_source(r.retriever_dir);

  IclSummary summary;
  summary.database_size = main_source.db.size();
  double similarity_sum = 0.0;
  std::int64_t stage_match[2] = {0, 0}, queries[2] = {0, 0};
  std::int64_t lagged = 0, led = 0;
  // Fills the contexts of samples[rows] from `src`, their retriever inputs the rows of `inputs`.
  auto fill = [&](std::vector<nlohmann::ordered_json>& samples, const at::Tensor& inputs,
                  const std::vector<std::int64_t>& rows, Source& src, bool train) {
    if (rows.empty()) return;
    const at::Tensor q = rag::embed_all(src.model, inputs.index_select(0, torch::tensor(rows, torch::kLong)), 256);
    std::vector<std::string> exclude;
    for (auto i : rows) exclude.push_back(samples[static_cast<std::size_t>(i)]["subject"].get<std::string>());
    const auto top =
        o.distinct_subjects ? src.db.search_distinct_subjects(q, o.k, exclude) : src.db.search(q, o.k, exclude);
    const at::Tensor idx = top.indices.contiguous(), sc = top.scores.contiguous();
    for (std::size_t r_i = 0; r_i < rows.size(); ++r_i) {
      const auto i = static_cast<std::size_t>(rows[r_i]);
      auto& s = samples[i];
      s["contexts"] = nlohmann::ordered_json::array();
      for (int j = 0; j < o.k; ++j) {
        const auto d = idx[static_cast<std::int64_t>(r_i)][j].item<std::int64_t>();
        const double score = sc[static_cast<std::int64_t>(r_i)][j].item<float>();
        RAGRUSS_CHECK(std::isfinite(score), "sample " << s["id"] << ": fewer than k = " << o.k
                                                      << " contexts from other subjects in " << src.dir.string()
                                                      << "/database");
        const auto& ctx_sample = c_train[static_cast<std::size_t>(src.entries[static_cast<std::size_t>(d)])];
        RAGRUSS_ASSERT(ctx_sample["subject"] != s["subject"]);
        s["contexts"].push_back(dataset::make_context(ctx_sample, score));
        if (j == 0) {
          similarity_sum += score;
          stage_match[train] += ctx_sample["stage"] == s["stage"];
          ++queries[train];
        }
      }
      // The k this sample trains with: drawn from the mix (train), all of them (test).
      s["k"] = train ? o.train_k_mix[Rng(o.seed, {0x69636cULL, i}).uniform_int(o.train_k_mix.size())] : o.k;
    }
  };
  auto all_rows = [](std::size_t n) {
    std::vector<std::int64_t> rows(n);
    for (std::size_t i = 0; i < n; ++i) rows[i] = static_cast<std::int64_t>(i);
    return rows;
  };
  // Contexts of the training split come from the same database as the test split's: computed from
  // the untouched samples (c_train is copied first, so a context never carries contexts itself).
  auto train_out = c_train, test_out = c_test;
  const at::Tensor train_inputs = shift_previous_stages(train_out, splits.train.inputs, wf, o, lagged, led);
  nlohmann::json folds = nlohmann::json::array();
  if (r.fold_retriever_dirs.empty()) {
    fill(train_out, train_inputs, all_rows(train_out.size()), main_source, true);
  } else {
    // Cross-fitting: each training subject's samples from the one fold retriever that held it out.
    std::map<std::string, std::string> fold_of;  // subject -> fold retriever folder
    std::vector<std::pair<fs::path, std::vector<std::string>>> held;
    for (const auto& dir : r.fold_retriever_dirs) {
      const fs::path file = dir / rag::kHoldoutFile;
      RAGRUSS_CHECK_FOUND(fs::exists(file), "--fold-retriever " << dir.string() << ": no " << rag::kHoldoutFile
                                                                << " (train-retriever with holdout_folds >= 2)");
      const auto info = nlohmann::json::parse(read_text_file(file), nullptr, false);
      RAGRUSS_CHECK(info.is_object() && info.contains("subjects") && info["subjects"].is_array(),
                    file.string() << ": subjects: expected a list of subject names");
      std::vector<std::string> subjects;
      for (const auto& name : info["subjects"]) {
        RAGRUSS_CHECK(name.is_string(), file.string() << ": subjects: expected names");
        const auto [it, fresh] = fold_of.emplace(name.get<std::string>(), dir.string());
        RAGRUSS_CHECK(fresh, file.string() << ": subject " << it->first << " is also held out by " << it->second);
        subjects.push_back(name.get<std::string>());
      }
      held.emplace_back(dir, subjects);
    }
    for (const auto& s : train_out) {
      const auto subject = s["subject"].get<std::string>();
      RAGRUSS_CHECK(fold_of.count(subject), "--fold-retriever: no fold retriever holds out training subject "
                                                << subject << " (" << r.fold_retriever_dirs.size() << " given)");
    }
    for (const auto& [dir, subjects] : held) {
      std::vector<std::int64_t> rows;
      for (std::size_t i = 0; i < train_out.size(); ++i)
        if (fold_of.at(train_out[i]["subject"].get<std::string>()) == dir.string())
          rows.push_back(static_cast<std::int64_t>(i));
      Source src = load_source(dir);
      fill(train_out, train_inputs, rows, src, true);
      folds.push_back({{"retriever", fs::absolute(dir).lexically_normal().string()},
                       {"subjects", subjects},
                       {"samples", rows.size()},
                       {"database_size", src.db.size()}});
    }
  }
  fill(test_out, splits.test.inputs, all_rows(test_out.size()), main_source, false);
  summary.train_samples = static_cast<std::int64_t>(train_out.size());
  summary.test_samples = static_cast<std::int64_t>(test_out.size());
  const std::int64_t all_queries = queries[0] + queries[1];
  summary.mean_similarity = all_queries ? similarity_sum / static_cast<double>(all_queries) : 0.0;
  summary.top1_stage_match =
      all_queries ? static_cast<double>(stage_match[0] + stage_match[1]) / static_cast<double>(all_queries) : 0.0;
  summary.train_top1_stage_match =
      queries[1] ? static_cast<double>(stage_match[1]) / static_cast<double>(queries[1]) : 0.0;
  summary.test_top1_stage_match =
      queries[0] ? static_cast<double>(stage_match[0]) / static_cast<double>(queries[0]) : 0.0;

  write_file_atomic(r.out_dir / "c_train.jsonl", jsonl(train_out));
  write_file_atomic(r.out_dir / "c_test.jsonl", jsonl(test_out));
  write_file_atomic(r.out_dir / "recipe.yaml", read_text_file(dataset::dataset_recipe_file(r.dataset_dir)));
  nlohmann::json info{{"format", kIclFormat},
                      {"format_version", kIclFormatVersion},
                      {"source_dataset", fs::absolute(r.dataset_dir).lexically_normal().string()},
                      {"retriever", fs::absolute(r.retriever_dir).lexically_normal().string()},
                      {"encoder_id", splits.features_encoder_id},
                      {"k", o.k},
                      {"distinct_subjects", o.distinct_subjects},
                      {"train_samples", summary.train_samples},
                      {"test_samples", summary.test_samples},
                      {"database_size", summary.database_size},
                      {"mean_top1_similarity", summary.mean_similarity},
                      {"top1_stage_match", summary.top1_stage_match},
                      {"train_top1_stage_match", summary.train_top1_stage_match},
                      {"test_top1_stage_match", summary.test_top1_stage_match},
                      {"fold_retrievers", folds},
                      {"train_previous_lagged", lagged},
                      {"train_previous_led", led}};
  write_file_atomic(r.out_dir / "icl.json", info.dump(2) + "\n");
  manifest.add_input(r.dataset_dir / "a.h5");
  manifest.add_input(c_train_file);
  manifest.add_input(c_test_file);
  manifest.add_input(r.features_file);
  manifest.add_input(r.retriever_dir / rag::kRetrieverWeightsFile);
  for (const auto& dir : r.fold_retriever_dirs) manifest.add_input(dir / rag::kRetrieverWeightsFile);
  for (const char* f : {"c_train.jsonl", "c_test.jsonl", "recipe.yaml", "icl.json"}) manifest.add_output(r.out_dir / f);
  manifest.info() = info;
  manifest.finish();
  RAGRUSS_LOG(info, "icl: " << summary.train_samples << " training and " << summary.test_samples << " test samples, "
                            << o.k << " contexts each from " << summary.database_size
                            << " entries; top-1 context of the "
                            << "sample's stage " << summary.top1_stage_match);
  return summary;
}

}  // namespace ragruss::vlm
