#pragma once
// `ragruss cross-validate`: retrieval Top@k over K folds of the subjects, so that a recipe is judged
// on every subject once rather than on one split of four. Each fold is a retriever-only dataset
// (a.h5 with that fold's subjects as the test split), a retriever trained on the rest and its
// Top@k table; the summary gives the mean and spread over folds and the rates pooled over all
// queries. One features file serves every fold: the frames do not depend on the split.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "ragruss/eval/topk.h"
#include "ragruss/rag/steps.h"
#include "ragruss/rag/train_retriever.h"

namespace ragruss::rag {

struct CrossValidateRequest {
  std::filesystem::path demos_dir;      // a `ragruss demos` run
  std::filesystem::path features_file;  // features of a dataset built from those demos and this recipe
  std::vector<ExtraTrainingData>
      extra;  // training splits every fold's retriever also trains on (and its database holds)
  std::filesystem::path out_dir;
  std::filesystem::path recipe_file = "datasets/carotid.yaml";
  std::vector<std::string> recipe_sets;  // --set overrides of the recipe (the split is the fold's)
  int folds = 8;
  int k = 2;
  RetrieverTrainOptions options;
  std::filesystem::path workflow_file;  // empty = the shipped carotid workflow
  int threads = 0;
};

// Runs (or resumes) every fold under out_dir/fold_<f>/ (dataset/, retriever/, topk/) and writes
// out_dir/summary.json and summary.md. A fold whose retriever finished is not retrained; a killed
// fold resumes from its checkpoint. out_dir/plan.json records the folds and the options; a rerun
// with other ones is refused. The `cross-validate` step: config.yaml first, manifest.json last (each
// fold's dataset, retriever and topk folder holds its own step's pair).
eval::CrossValidation run_cross_validate(const CrossValidateRequest& request);

}  // namespace ragruss::rag
