#include "ragruss/rag/cross_validate.h"

#include <cmath>
#include <iomanip>
#include <sstream>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/rag/steps.h"
#include "ragruss/train/distributed.h"

namespace ragruss::rag {

namespace fs = std::filesystem;

eval::CrossValidation run_cross_validate(const CrossValidateRequest& r) {
  RunManifest manifest("cross-validate", r.out_dir, r.options.seed);
  YAML::Node cfg;
  cfg["retriever"] = config::to_yaml(r.options);
  cfg["folds"] = r.folds;
  cfg["k"] = r.k;
  cfg["recipe"] = r.recipe_file.string();
  for (const auto& s : r.recipe_sets) cfg["recipe_sets"].push_back(s);
  manifest.write_config(cfg);
  const std::vector<std::string> subjects = dataset::demo_subjects(r.demos_dir);
  eval::CrossValidation cv;
  cv.fold_subjects = eval::subject_folds(subjects, r.folds);
  RAGRUSS_CHECK(r.k >= 1, "k: " << r.k << " must be at least 1");
  RAGRUSS_CHECK_FOUND(fs::exists(r.features_file), r.features_file.string() << ": features file not found");
  ensure_output_dir(r.out_dir);

  // What the folds were made with; a rerun into the same folder must match it, or its finished
  // retrievers would be taken for this recipe's.
  nlohmann::ordered_json plan;
  plan["format"] = "ragruss.cross_validation_plan";
  plan["demos"] = fs::absolute(r.demos_dir).lexically_normal().string();
  plan["features"] = fs::absolute(r.features_file).lexically_normal().string();
  plan["features_sha256"] = sha256_file(r.features_file);
  nlohmann::ordered_json extra = nlohmann::ordered_json::array();
  for (const auto& x : r.extra) {
    RAGRUSS_CHECK_FOUND(fs::exists(x.features_file), x.features_file.string() << ": features file not found");
    extra.push_back({{"dataset", fs::absolute(x.dataset_dir).lexically_normal().string()},
                     {"features", fs::absolute(x.features_file).lexically_normal().string()},
                     {"features_sha256", sha256_file(x.features_file)}});
  }
  if (!r.extra.empty()) plan["extra_training"] = extra;
  plan["recipe"] = r.recipe_file.string();
  plan["recipe_sets"] = r.recipe_sets;
  plan["folds"] = cv.fold_subjects;
  plan["k"] = r.k;
  plan["retriever"] = YAML::Dump(config::to_yaml(r.options));
  const fs::path plan_file = r.out_dir / "plan.json";
  if (fs::exists(plan_file)) {
    const auto old = nlohmann::ordered_json::parse(read_text_file(plan_file), nullptr, false);
    RAGRUSS_CHECK(old == plan, plan_file.string() << ": this folder holds folds of other inputs or options; "
                                                     "delete it to start over, or choose another --out");
  } else {
    write_file_atomic(plan_file, plan.dump(2) + "\n");
  }

  train::ProcessGroup group(train::DistributedEnv{}, train::ProcessGroupOptions{});
  for (std::size_t f = 0; f < cv.fold_subjects.size(); ++f) {
    const fs::path dir = r.out_dir / ("fold_" + std::to_string(f));
    std::string list;
    for (const auto& s : cv.fold_subjects[f]) list += (list.empty() ? "" : ",") + s;
    RAGRUSS_LOG(info,
                "cross-validate: fold " << f + 1 << " of " << cv.fold_subjects.size() << ": test subjects " << list);
    dataset::DatasetRequest d;
    d.demos_dir = r.demos_dir;
    d.recipe_file = r.recipe_file;
    d.recipe_sets = r.recipe_sets;
    d.recipe_sets.push_back("split.train_subjects=[]");
    d.recipe_sets.push_back("split.test_subjects=[" + list + "]");
    d.out_dir = dir / "dataset";
    d.retriever_only = true;
    d.threads = r.threads;
    if (!fs::exists(d.out_dir / "manifest.json")) dataset::run_dataset(d);

    TrainRetrieverRequest t;
    t.dataset_dir = d.out_dir;
    t.features_file = r.features_file;
    t.extra = r.extra;
    t.out_dir = dir / "retriever";
    t.options = r.options;
    t.workflow_file = r.workflow_file;
    run_train_retriever(t, group);

    EvalTopkRequest e;
    e.retriever_dir = t.out_dir;
    e.dataset_dir = d.out_dir;
    e.features_file = r.features_file;
    e.out_dir = dir / "topk";
    e.k = r.k;
    e.workflow_file = r.workflow_file;
    cv.reports.push_back(run_eval_topk(e));
    RAGRUSS_LOG(info, "cross-validate: fold " << f + 1 << ": Top@1 " << 100.0 * cv.reports.back().average[0] << " %");
  }
  const auto summary = cv.summary();
  write_file_atomic(r.out_dir / "summary.json", summary.dump(2) + "\n");
  write_file_atomic(r.out_dir / "summary.md", cv.to_markdown());
  manifest.add_input(r.features_file);
  for (const auto& x : r.extra) {
    manifest.add_input(x.dataset_dir / "a.h5");
    manifest.add_input(x.features_file);
  }
  manifest.add_input(r.demos_dir / "manifest.json");
  manifest.add_output(r.out_dir / "summary.json");
  manifest.add_output(r.out_dir / "summary.md");
  manifest.info() = {
      {"folds", r.folds}, {"mean", summary["mean"]["average"]}, {"pooled", summary["pooled"]["average"]}};
  manifest.finish();
  return cv;
}

}  // namespace ragruss::rag
