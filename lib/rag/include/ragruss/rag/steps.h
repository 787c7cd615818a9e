#pragma once
// The retriever's pipeline steps over files: dataset A (a.h5) + features.h5 -> RetrieverData, and
// the `train-retriever` / `eval-topk` runs with their outputs and manifests.
#include <filesystem>
#include <string>
#include <vector>

#include "ragruss/eval/topk.h"
#include "ragruss/rag/database.h"
#include "ragruss/rag/train_retriever.h"

namespace ragruss::workflow {
class Workflow;
}

namespace ragruss::rag {

struct RetrieverSplits {
  RetrieverData train, test;
  std::vector<ContextItem> train_items, test_items;
  std::vector<std::string> stage_names;
  std::vector<std::string> subjects;  // a.h5's subject names; RetrieverData::subjects index them
  std::string features_encoder_id;
};

// The workflow's stage embeddings as retriever_input's table: (stage_count + 1, embedding_dim)
// float32, row 0 = no previous stage.
at::Tensor stage_embedding_table(const workflow::Workflow& wf);

// Reads <dataset>/a.h5 and the features file; checks every frame of the dataset has features and the
// widths agree. Row i of each split is a.h5's row i.
RetrieverSplits load_retriever_splits(const std::filesystem::path& dataset_dir,
                                      const std::filesystem::path& features_file, const workflow::Workflow& wf);

// A further dataset whose training split joins the retriever's training data and its database: more
// subjects to learn the stage boundaries from (e.g. the encoder's pretraining cohort, whose subjects
// are none of the experiment's). Its features must come from the same encoder.
struct ExtraTrainingData {
  std::filesystem::path dataset_dir, features_file;
};

// Appends `extra`'s training split to `into`'s: rows, triplets (offset to the new rows), subjects
// (numbered after into's) and context items (source = `source`, subject "<source>/<name>"), so that
// every triplet still pairs rows of one dataset and no two datasets' subjects share an index.
// Throws Error when the stage names, input widths, triplets per entry or encoders differ.
void append_training_split(RetrieverSplits& into, const RetrieverSplits& extra, const std::string& source);

// Throws when <retriever_dir>/features_encoder_id.txt (written by train-retriever) names another
// encoder than `encoder_id`, the encoder of features_file; a retriever folder without it passes.
void check_retriever_encoder(const std::filesystem::path& retriever_dir, const std::filesystem::path& features_file,
                             const std::string& encoder_id);

// Cross-fitting (RetrieverTrainOptions::holdout_folds): the subjects fold `fold` of `folds` holds out
// of `subjects` (sorted by name, the i-th in fold i mod folds).
std::vector<std::string> holdout_subjects(std::vector<std::string> subjects, int folds, int fold);
// Keeps the training rows whose `keep` is true: inputs, stages, subjects, previous stages and items
// are subset and triplets renumbered. A triplet naming a dropped row is replaced by the anchor's next
// triplet that names none (in order, cyclically); an anchor left without any is dropped as well, until
// none is. Returns the rows dropped for that reason.
std::int64_t keep_training_rows(RetrieverSplits& splits, std::vector<char> keep);
// out_dir/holdout.json of a cross-fitting retriever: {"folds", "fold", "subjects": [held-out names]}.
inline constexpr const char* kHoldoutFile = "holdout.json";

struct TrainRetrieverRequest {
  std::filesystem::path dataset_dir, features_file, out_dir;
  std::vector<ExtraTrainingData> extra;  // training splits added to dataset_dir's (the test split stays its own)
  RetrieverTrainOptions options;
  std::filesystem::path workflow_file;  // empty = the shipped carotid workflow
};
// Trains (resuming when out_dir/checkpoint holds a run) and writes out_dir/database/ (the training
// entries' embeddings and context items, those of the extra datasets included) plus retriever
// weights; the `train-retriever` step: config.yaml first and, on rank 0 when done, manifest.json.
RetrieverTrainResult run_train_retriever(const TrainRetrieverRequest& request, train::ProcessGroup& group);

struct EvalTopkRequest {
  std::filesystem::path retriever_dir, dataset_dir, features_file, out_dir;
  int k = 2;
  std::filesystem::path workflow_file;
};
// Test-subject queries against the training database: topk.json, topk.md, confusion.csv, and
// queries.csv (one row per query, a.h5 test row order: subject, last frame, stage, then per rank the
// retrieved context's stage, subject and cosine score); the `eval-topk` step (config.yaml, manifest.json).
eval::TopkReport run_eval_topk(const EvalTopkRequest& request);

}  // namespace ragruss::rag
