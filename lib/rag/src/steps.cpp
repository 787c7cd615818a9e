#include "ragruss/rag/steps.h"

#include <torch/torch.h>

#include <algorithm>
#include <cstdio>
#include <memory>
#include <system_error>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/features/features.h"
#include "ragruss/h5/h5.h"
#include "ragruss/train/distributed.h"
#include "ragruss/workflow/workflow.h"

namespace fs = std::filesystem;
namespace h5 = ragruss::h5;

namespace ragruss::rag {

at::Tensor stage_embedding_table(const workflow::Workflow& wf) {
  std::vector<float> rows;
  for (int s = 0; s <= wf.stage_count(); ++s) {
    const auto e = wf.embedding(s);
    rows.insert(rows.end(), e.begin(), e.end());
  }
  return torch::tensor(rows).view({wf.stage_count() + 1, wf.embedding_dim()});
}

namespace {

// (S + 1) bool, row s = wf.same_motion_as_next(s): RetrieverData::same_motion_next.
at::Tensor same_motion_table(const workflow::Workflow& wf) {
  at::Tensor t = torch::zeros({wf.stage_count() + 1}, torch::kBool);
  for (int s = 1; s <= wf.stage_count(); ++s) t[s] = wf.same_motion_as_next(s);
  return t;
}

workflow::Workflow load_workflow(const fs::path& file) {
  return file.empty() ? workflow::Workflow::load_default() : workflow::Workflow::load(file);
}

at::Tensor as_long(const std::vector<std::int32_t>& v) {
  std::vector<std::int64_t> w(v.begin(), v.end());
  return torch::tensor(w, torch::kLong);
}

void read_split(const h5::File& a, const std::string& group, const at::Tensor& cls, const at::Tensor& stage_table,
                const std::vector<std::string>& subjects, RetrieverData& data, std::vector<ContextItem>& items) {
  const auto first = a.read<std::int64_t>(group + "/first_frame");
  const auto last = a.read<std::int64_t>(group + "/last_frame");
  const auto prev = a.read<std::int32_t>(group + "/previous_stage");
  const auto stage = a.read<std::int32_t>(group + "/stage");
  const auto subject = a.read<std::int32_t>(group + "/subject");
  const auto n = static_cast<std::int64_t>(first.size());
  RAGRUSS_CHECK(last.size() == first.size() && prev.size() == first.size() && stage.size() == first.size() &&
                    subject.size() == first.size(),
                a.path().string() << ": " << group << ": tables of different lengths");
  const auto frames = cls.size(0);
  for (std::int64_t i = 0; i < n; ++i)
    RAGRUSS_CHECK(first[i] >= 0 && first[i] < frames && last[i] >= 0 && last[i] < frames,
                  "features file holds " << frames << " frames but dataset A " << group << " row " << i
                                         << " references frame " << std::max(first[i], last[i])
                                         << " (features computed for another dataset?)");
  const at::Tensor f = torch::tensor(first, torch::kLong), l = torch::tensor(last, torch::kLong);
  data.stages = as_long(stage);
  data.subjects = as_long(subject);
  data.previous = as_long(prev);
  data.stage_table = stage_table;
  data.inputs = n ? retriever_input(cls.index_select(0, l), cls.index_select(0, f), as_long(prev), stage_table)
                  : torch::empty({0, 2 * cls.size(1) + stage_table.size(1)});
  items.resize(static_cast<std::size_t>(n));
  for (std::int64_t i = 0; i < n; ++i) {
    auto& it = items[static_cast<std::size_t>(i)];
    it.id = group + "_" + std::to_string(i);
    RAGRUSS_CHECK(subject[i] >= 0 && static_cast<std::size_t>(subject[i]) < subjects.size(),
                  a.path().string() << ": " << group << "/subject row " << i << " out of range");
    it.subject = subjects[static_cast<std::size_t>(subject[i])];
    it.frame_first = std::to_string(first[i]);
    it.frame_last = std::to_string(last[i]);
    it.prev_stage = prev[i];
    it.stage = stage[i];
  }
}

}  // namespace

RetrieverSplits load_retriever_splits(const fs::path& dataset_dir, const fs::path& features_file,
                                      const workflow::Workflow& wf) {
  return with_context("loading dataset A from " + dataset_dir.string(), [&] {
    const fs::path a_path = dataset_dir / "a.h5";
    RAGRUSS_CHECK_FOUND(fs::exists(a_path), a_path.string() << ": no such file (run ragruss dataset first)");
    auto a = h5::File::open(a_path);
    a.require_format(dataset::kDatasetAFormat, dataset::kDatasetAFormatVersion);
    RetrieverSplits s;
    s.stage_names = a.attribute_strings("/", "stage_names");
    std::vector<std::string> wf_names;
    for (int i = 1; i <= wf.stage_count(); ++i) wf_names.push_back(wf.stage(i).name);
    RAGRUSS_CHECK(s.stage_names == wf_names, a_path.string() << ": stage_names differ from the workflow's stages");
    const auto subjects = a.attribute_strings("/", "subjects");
    s.subjects = subjects;
    // The frame count: recorded in a.h5 (a retriever-only fold has no frame store), or the store's.
    const std::int64_t store_frames =
        a.has_attribute("/", "frames")
            ? a.attribute_int("/", "frames")
            : static_cast<std::int64_t>(h5::File::open(dataset_dir / "frames.h5").open_dataset("images").shape().at(0));
    const auto features = features::FeatureFile::open(features_file);
    RAGRUSS_CHECK(features.frames() == store_frames,
                  features_file.string() << ": holds features of " << features.frames() << " frames, the dataset has "
                                         << store_frames << " (run ragruss features on this dataset)");
    s.features_encoder_id = features.encoder_id();
    const at::Tensor cls = features.cls();
    const at::Tensor table = stage_embedding_table(wf);
    read_split(a, "train", cls, table, subjects, s.train, s.train_items);
    read_split(a, "test", cls, table, subjects, s.test, s.test_items);
    s.train.same_motion_next = s.test.same_motion_next = same_motion_table(wf);
    std::vector<std::uint64_t> shape;
    const auto trip = a.read<std::int64_t>("train/triplets", &shape);
    RAGRUSS_CHECK(shape.size() == 3 && shape[0] == static_cast<std::uint64_t>(s.train.size()) && shape[2] == 2,
                  a_path.string() << ": train/triplets: expected (W_train, K, 2)");
    s.train.triplets = torch::tensor(trip, torch::kLong)
                           .view({static_cast<std::int64_t>(shape[0]), static_cast<std::int64_t>(shape[1]), 2});
    return s;
  });
}

void append_training_split(RetrieverSplits& into, const RetrieverSplits& extra, const std::string& source) {
  RAGRUSS_CHECK(extra.train.size() > 0, source << "/a.h5: the training split is empty");
  RAGRUSS_CHECK(extra.stage_names == into.stage_names, source << "/a.h5: stage_names differ from the main dataset's");
  RAGRUSS_CHECK(extra.features_encoder_id == into.features_encoder_id,
                source << ": its features come from another encoder than the main dataset's (encoder_id "
                       << extra.features_encoder_id << " against " << into.features_encoder_id << ")");
  auto& t = into.train;
  const auto& e = extra.train;
  RAGRUSS_CHECK(e.inputs.size(1) == t.inputs.size(1), source << ": retriever input width " << e.inputs.size(1)
                                                             << " differs from the main dataset's "
                                                             << t.inputs.size(1));
  RAGRUSS_CHECK(e.triplets.size(1) == t.triplets.size(1), source << "/a.h5: " << e.triplets.size(1)
                                                                 << " triplets per entry, the main dataset has "
                                                                 << t.triplets.size(1));
  const std::int64_t row0 = t.size();
  const auto subject0 = static_cast<std::int64_t>(into.subjects.size());
  t.inputs = torch::cat({t.inputs, e.inputs});
  t.stages = torch::cat({t.stages, e.stages});
  t.subjects = torch::cat({t.subjects, e.subjects + subject0});
  t.triplets = torch::cat({t.triplets, e.triplets + row0});
  for (const auto& name : extra.subjects) into.subjects.push_back(source + "/" + name);
  for (auto it : extra.train_items) {
    it.source = source;
    it.subject = source + "/" + it.subject;
    into.train_items.push_back(std::move(it));
  }
}

void check_retriever_encoder(const fs::path& retriever_dir, const fs::path& features_file,
                             const std::string& encoder_id) {
  const fs::path id_file = retriever_dir / "features_encoder_id.txt";
  if (!fs::exists(id_file)) return;
  std::string id = read_text_file(id_file);
  while (!id.empty() && (id.back() == '\n' || id.back() == '\r')) id.pop_back();
  RAGRUSS_CHECK(id == encoder_id, features_file.string() << ": features come from another encoder than the retriever "
                                                         << retriever_dir.string() << " was trained on");
}

std::vector<std::string> holdout_subjects(std::vector<std::string> subjects, int folds, int fold) {
  RAGRUSS_CHECK(folds >= 2 && fold >= 0 && fold < folds,
                "holdout_fold: " << fold << " is not a fold of holdout_folds = " << folds);
  std::sort(subjects.begin(), subjects.end());
  subjects.erase(std::unique(subjects.begin(), subjects.end()), subjects.end());
  RAGRUSS_CHECK(static_cast<int>(subjects.size()) >= folds,
                "holdout_folds: " << folds << " folds of " << subjects.size() << " training subjects");
  std::vector<std::string> out;
  for (std::size_t i = 0; i < subjects.size(); ++i)
    if (static_cast<int>(i % static_cast<std::size_t>(folds)) == fold) out.push_back(subjects[i]);
  return out;
}

std::int64_t keep_training_rows(RetrieverSplits& splits, std::vector<char> keep) {
  auto& t = splits.train;
  const std::int64_t n = t.size();
  RAGRUSS_CHECK(static_cast<std::int64_t>(keep.size()) == n, "keep_training_rows: one flag per row");
  const std::int64_t kk = t.triplets.size(1);
  const at::Tensor trip = t.triplets.contiguous();
  const std::int64_t* tp = trip.data_ptr<std::int64_t>();
  std::vector<std::int64_t> replaced(static_cast<std::size_t>(n * kk * 2));
  std::int64_t orphaned = 0;
  for (bool changed = true; changed;) {  // dropping an anchor can orphan another
    changed = false;
    for (std::int64_t i = 0; i < n; ++i) {
      if (!keep[static_cast<std::size_t>(i)]) continue;
      auto valid = [&](std::int64_t j) {
        const std::int64_t p = tp[(i * kk + j) * 2], q = tp[(i * kk + j) * 2 + 1];
        return keep[static_cast<std::size_t>(p)] && keep[static_cast<std::size_t>(q)];
      };
      bool any = false;
      for (std::int64_t j = 0; j < kk && !any; ++j) any = valid(j);
      if (!any) {
        keep[static_cast<std::size_t>(i)] = 0;
        ++orphaned;
        changed = true;
        continue;
      }
      for (std::int64_t j = 0; j < kk; ++j) {
        std::int64_t src = j;
        while (!valid(src)) src = (src + 1) % kk;
        replaced[static_cast<std::size_t>((i * kk + j) * 2)] = tp[(i * kk + src) * 2];
        replaced[static_cast<std::size_t>((i * kk + j) * 2 + 1)] = tp[(i * kk + src) * 2 + 1];
      }
    }
  }
  std::vector<std::int64_t> rows, new_index(static_cast<std::size_t>(n), -1);
  for (std::int64_t i = 0; i < n; ++i)
    if (keep[static_cast<std::size_t>(i)]) {
      new_index[static_cast<std::size_t>(i)] = static_cast<std::int64_t>(rows.size());
      rows.push_back(i);
    }
  std::vector<std::int64_t> kept_trip;
  kept_trip.reserve(rows.size() * static_cast<std::size_t>(kk) * 2);
  std::vector<ContextItem> items;
  for (auto i : rows) {
    for (std::int64_t j = 0; j < 2 * kk; ++j)
      kept_trip.push_back(new_index[static_cast<std::size_t>(replaced[static_cast<std::size_t>(i * kk * 2 + j)])]);
    items.push_back(splits.train_items[static_cast<std::size_t>(i)]);
  }
  const at::Tensor idx = torch::tensor(rows, torch::kLong);
  t.inputs = t.inputs.index_select(0, idx);
  t.stages = t.stages.index_select(0, idx);
  t.subjects = t.subjects.index_select(0, idx);
  if (t.previous.defined()) t.previous = t.previous.index_select(0, idx);
  t.triplets = torch::tensor(kept_trip, torch::kLong).view({static_cast<std::int64_t>(rows.size()), kk, 2});
  splits.train_items = std::move(items);
  return orphaned;
}

RetrieverTrainResult run_train_retriever(const TrainRetrieverRequest& r, train::ProcessGroup& group) {
  const bool writer = group.env().is_main();  // only rank 0 writes the run's records
  std::unique_ptr<RunManifest> manifest;
  if (writer) {
    manifest = std::make_unique<RunManifest>("train-retriever", r.out_dir, r.options.seed);
    manifest->write_config(config::to_yaml(r.options));
  }
  const auto wf = load_workflow(r.workflow_file);
  auto splits = load_retriever_splits(r.dataset_dir, r.features_file, wf);
  RAGRUSS_CHECK(splits.train.size() > 0, r.dataset_dir.string() << "/a.h5: the training split is empty");
  nlohmann::json holdout;  // cross-fitting: the fold's subjects leave training and the database
  if (r.options.holdout_folds > 0) {
    std::vector<std::string> names;
    for (const auto& it : splits.train_items) names.push_back(it.subject);
    const auto held = holdout_subjects(names, r.options.holdout_folds, r.options.holdout_fold);
    std::vector<char> keep(static_cast<std::size_t>(splits.train.size()));
    for (std::size_t i = 0; i < keep.size(); ++i)
      keep[i] = std::find(held.begin(), held.end(), splits.train_items[i].subject) == held.end();
    const std::int64_t before = splits.train.size();
    const std::int64_t orphaned = keep_training_rows(splits, std::move(keep));
    RAGRUSS_CHECK(splits.train.size() > 0, "holdout_fold " << r.options.holdout_fold << ": no training rows remain");
    holdout = {{"folds", r.options.holdout_folds},
               {"fold", r.options.holdout_fold},
               {"subjects", held},
               {"rows_held_out", before - splits.train.size() - orphaned},
               {"rows_without_triplets", orphaned}};
    RAGRUSS_LOG(info, "train-retriever: fold " << r.options.holdout_fold << " of " << r.options.holdout_folds
                                               << " holds out " << held.size() << " subjects; " << splits.train.size()
                                               << " of " << before << " training rows remain");
  } else {
    RAGRUSS_CHECK(r.options.holdout_fold == 0, "holdout_fold: set without holdout_folds");
  }
  for (const auto& x : r.extra) {
    std::error_code ec;  // a missing folder is not equivalent; loading it names what is missing
    RAGRUSS_CHECK(!fs::equivalent(x.dataset_dir, r.dataset_dir, ec),
                  x.dataset_dir.string() << ": an extra training dataset must be another dataset than --dataset");
    append_training_split(splits, load_retriever_splits(x.dataset_dir, x.features_file, wf), x.dataset_dir.string());
  }
  const RetrieverData* val = splits.test.size() > 0 ? &splits.test : nullptr;
  auto result = train_retriever(r.options, splits.train, val, r.out_dir, group);
  if (!writer) return result;
  ResMlp model = load_retriever(r.out_dir);
  const at::Tensor emb = embed_all(model, splits.train.inputs, r.options.val_batch_size);
  DatabaseOptions save_only;  // the search copies are rebuilt on load
  save_only.projection = 0;
  ContextDatabase(emb, splits.train_items, save_only).save(r.out_dir / "database");
  write_file_atomic(r.out_dir / "features_encoder_id.txt", splits.features_encoder_id + "\n");
  if (!holdout.is_null()) write_file_atomic(r.out_dir / kHoldoutFile, holdout.dump(2) + "\n");

  manifest->add_input(r.dataset_dir / "a.h5");
  manifest->add_input(r.features_file);
  for (const auto& x : r.extra) {
    manifest->add_input(x.dataset_dir / "a.h5");
    manifest->add_input(x.features_file);
  }
  for (const char* f : {kRetrieverWeightsFile, kRetrieverOptionsFile, "database"}) manifest->add_output(r.out_dir / f);
  if (!holdout.is_null()) manifest->add_output(r.out_dir / kHoldoutFile);
  manifest->info() = {{"steps", result.steps},
                      {"final_train_loss", result.final_train_loss},
                      {"last_validation", result.last_validation},
                      {"resumed", result.resumed},
                      {"world_size", group.env().world_size}};
  if (!holdout.is_null()) manifest->info()["holdout"] = holdout;
  manifest->finish();
  return result;
}

namespace {

// The step's work: the queries, the table and its files.
eval::TopkReport evaluate_topk(const EvalTopkRequest& r) {
  const auto wf = load_workflow(r.workflow_file);
  auto splits = load_retriever_splits(r.dataset_dir, r.features_file, wf);
  RAGRUSS_CHECK(splits.test.size() > 0, r.dataset_dir.string() << "/a.h5: the test split is empty: nothing to query");
  check_retriever_encoder(r.retriever_dir, r.features_file, splits.features_encoder_id);
  ResMlp model = load_retriever(r.retriever_dir);
  const auto db = ContextDatabase::load(r.retriever_dir / "database");
  RAGRUSS_CHECK(r.k >= 1 && r.k <= db.size(),
                "k = " << r.k << " is out of range: the database holds " << db.size() << " contexts");
  const at::Tensor q = embed_all(model, splits.test.inputs, 256);
  SearchStats stats;
  const auto top = db.search(q, r.k, {}, SearchMethod::kAuto, &stats);
  RAGRUSS_LOG(info,
              "eval-topk: " << q.size(0) << " queries against " << db.size() << " contexts, first pass "
                            << (db.projection_directions() > 0
                                    ? "a projection on " + std::to_string(db.projection_directions()) + " directions"
                                    : std::string("int8"))
                            << ", " << stats.rescored / std::max<std::int64_t>(1, stats.queries)
                            << " rows scored exactly per query");
  const at::Tensor idx = top.indices.contiguous(), sc = top.scores.contiguous();
  const auto* ip = idx.data_ptr<std::int64_t>();
  const auto* sp = sc.data_ptr<float>();
  const auto hit_of = [&](std::size_t q, int j) -> const ContextItem& {
    return db.items()[static_cast<std::size_t>(ip[q * static_cast<std::size_t>(r.k) + static_cast<std::size_t>(j)])];
  };
  const at::Tensor query_stages = splits.test.stages.to(torch::kLong).contiguous();
  std::vector<int> stages(splits.test_items.size());
  std::vector<std::vector<int>> retrieved(splits.test_items.size());
  std::vector<std::string> query_subjects;
  for (std::size_t q = 0; q < splits.test_items.size(); ++q) {
    stages[q] = static_cast<int>(query_stages.data_ptr<std::int64_t>()[q]);
    for (int j = 0; j < r.k; ++j) retrieved[q].push_back(hit_of(q, j).stage);
    query_subjects.push_back(splits.test_items[q].subject);
  }
  auto report = eval::topk_report(stages, retrieved, splits.stage_names, r.k, query_subjects);
  nlohmann::json report_json = report.to_json();
  std::string md = report.to_markdown("Retrieval Top@k (test subjects vs training database)");
  // Where the dataset's recipe holds back stage entries in training (label_delay_steps), the
  // database calls those stages one frame late by design: Top@k also without the test queries on a
  // delayed stage's first frame.
  if (const fs::path recipe_file = dataset::dataset_recipe_file(r.dataset_dir); !recipe_file.empty()) {
    const dataset::Recipe recipe = dataset::load_recipe(recipe_file);
    std::vector<int> kept_stages;
    std::vector<std::vector<int>> kept_retrieved;
    for (std::size_t q = 0; q < stages.size(); ++q) {
      if (dataset::on_delayed_entry(recipe, wf, stages[q], splits.test_items[q].prev_stage)) continue;
      kept_stages.push_back(stages[q]);
      kept_retrieved.push_back(retrieved[q]);
    }
    const auto excluded = static_cast<std::int64_t>(stages.size() - kept_stages.size());
    if (excluded > 0) {
      const auto away = eval::topk_report(kept_stages, kept_retrieved, splits.stage_names, r.k);
      report_json["away_from_delayed_entries"] = {{"excluded", excluded}, {"average", away.to_json()["average"]}};
      char line[96];
      md +=
          "\n## Without the queries on a delayed stage's first frame\n\nThe dataset's training labels hold back the "
          "entry of some stages (label_delay_steps), so the database names the stage before on their first "
          "frames; without the " +
          std::to_string(excluded) + " test queries there (average over stages):";
      for (int k = 0; k < r.k; ++k) {
        std::snprintf(line, sizeof line, " Top@%d %.1f %%%s", k + 1, 100.0 * away.average[static_cast<std::size_t>(k)],
                      k + 1 < r.k ? "," : ".\n");
        md += line;
      }
    }
  }
  ensure_output_dir(r.out_dir);
  write_file_atomic(r.out_dir / "topk.json", report_json.dump(2) + "\n");
  write_file_atomic(r.out_dir / "topk.md", md);
  write_file_atomic(r.out_dir / "confusion.csv", report.confusion_csv());
  // Every query and what it retrieved, for analyses the table does not make (misses per subject).
  std::string rows = "query,subject,last_frame,stage";
  for (int j = 1; j <= r.k; ++j)
    rows += ",stage_" + std::to_string(j) + ",subject_" + std::to_string(j) + ",score_" + std::to_string(j);
  rows += "\n";
  for (std::size_t q = 0; q < splits.test_items.size(); ++q) {
    const auto& it = splits.test_items[q];
    rows += std::to_string(q) + "," + it.subject + "," + it.frame_last + "," + std::to_string(it.stage);
    for (int j = 0; j < r.k; ++j) {
      const auto& hit = hit_of(q, j);
      char score[32];
      std::snprintf(score, sizeof score, "%.6f",
                    static_cast<double>(sp[q * static_cast<std::size_t>(r.k) + static_cast<std::size_t>(j)]));
      rows += "," + std::to_string(hit.stage) + "," + hit.subject + "," + score;
    }
    rows += "\n";
  }
  write_file_atomic(r.out_dir / "queries.csv", rows);
  return report;
}

}  // namespace

eval::TopkReport run_eval_topk(const EvalTopkRequest& r) {
  RunManifest manifest("eval-topk", r.out_dir, 0);
  YAML::Node cfg;
  cfg["k"] = r.k;
  manifest.write_config(cfg);
  const eval::TopkReport report = evaluate_topk(r);
  manifest.add_input(r.retriever_dir / kRetrieverWeightsFile);
  manifest.add_input(r.dataset_dir / "a.h5");
  for (const char* f : {"topk.json", "topk.md", "confusion.csv", "queries.csv"}) manifest.add_output(r.out_dir / f);
  manifest.info() = report.to_json();
  manifest.finish();
  return report;
}

}  // namespace ragruss::rag
