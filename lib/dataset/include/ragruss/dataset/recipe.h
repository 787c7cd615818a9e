#pragma once
// Dataset recipes (datasets/*.yaml): windowing, the subject split, triplet sampling and the
// question/answer texts of datasets B and C. Stage names, explanations and APIs come from the
// workflow file; the recipe only adds phrasings and anatomical answers keyed by stage name.
#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace ragruss::workflow {
class Workflow;
}

namespace ragruss::dataset {

inline constexpr const char* kRecipeFormat = "ragruss.dataset_recipe";
inline constexpr int kRecipeFormatVersion = 1;

struct SplitOptions {
  // With no explicit lists: a seeded shuffle of the demos' subjects, the first test_count are test,
  // the next train_count train; the two must add up to the number of subjects.
  int train_count = 28;                     // [0, 100000]
  int test_count = 4;                       // [0, 100000]
  std::vector<std::string> train_subjects;  // explicit train subjects (subject ids)
  std::vector<std::string> test_subjects;   // explicit test subjects; alone: train = every other subject
  template <class V>
  void fields(V& v);
};

struct TripletOptions {
  int per_entry = 20;                     // triplets per dataset-A training entry, [1, 10000]
  double adjacent_negative_fraction = 0;  // share of negatives drawn from the adjacent stages (harder), [0, 1]
  // (ours) Transition triplets: for an entry whose current frame is at most boundary_steps steps from
  // a stage boundary of its scan, this share of its triplets takes the positive from the same stage
  // and the negative from an adjacent stage, both from other subjects and both within boundary_steps
  // of a boundary: hard pairs where the open-loop errors are (experiments/history.md, "Where the
  // open-loop errors are"). 0 = off; off, the triplets are the same draws as without the option.
  double boundary_fraction = 0;  // [0, 1]
  int boundary_steps = 2;        // [1, 1000]
  template <class V>
  void fields(V& v);
};

struct StageQA {
  // Several phrasings, one drawn per sample (b_questions: generic): questions that do not name what
  // the stage shows, the same for every transverse stage.
  std::vector<std::string> questions;
  // Phrasings that ask about this stage's own anatomy (b_questions: stage_specific); needed for every
  // stage only under that reading.
  std::vector<std::string> specific_questions;
  std::string answer;  // the stage's anatomical features
  template <class V>
  void fields(V& v);
};

struct DatasetCOptions {
  // Phrasings; "{previous_stage}" is replaced by the previous stage's name (or no_previous_stage).
  std::vector<std::string> stage_questions;
  std::vector<std::string> explanation_questions;
  std::vector<std::string> api_questions;
  std::string no_previous_stage = "No previous stage";
  int contexts_k = 2;  // retrieved contexts per sample the retriever fills in later, [0, 64]
  template <class V>
  void fields(V& v);
};

struct Recipe {
  std::string format = kRecipeFormat;
  int format_version = kRecipeFormatVersion;
  std::string name = "carotid";
  std::string workflow = "configs/workflow/carotid.yaml";
  std::uint64_t seed = 0;  // split, triplets and question choice (--seed overrides)
  int window_frames = 5;   // frames per sliding window, [2, 1000]
  // (ours) Also the windows of an examination's first steps, as the closed loop queries them: for each
  // scan that starts at the first waypoint (offset 0), the steps t = 0 .. window_frames - 2 with the
  // earlier frame clamped to the scan's first (the same frame at t = 0) and, at t = 0, no previous
  // stage. Without them the closed loop's first query ("No previous stage") is one no training sample
  // has (experiments/history.md, "The first step of the closed loop").
  bool start_windows = false;
  // (ours) Later labels for the stages whose answer starts a motion the closed loop cannot take back
  // (turn back, rotate, stop): stage name -> steps, [0, 100]. In the training split only, where a scan
  // enters such a stage, its first `steps` frames keep the stage and next API of the frame before, as
  // window labels (dataset A and its triplets, dataset C, the retrieval database, the previous stage
  // of later windows). The frames' own labels (frames.h5, dataset B) and the test split keep the stage
  // rules, so eval-topk and eval-answers still score against them. A model trained so calls such a
  // stage one step later: an early call fails its closed-loop column, a late one costs a step
  // (experiments/history.md, "Where the plain loop loses its completion columns").
  std::map<std::string, int> label_delay_steps;
  // (ours) Share of the training windows whose previous stage the delay changed (the frame before the
  // window's last is one of a held entry) that name the stage rules' previous stage instead, [0, 1]:
  // the test split's windows and a closed loop that called the stage on time ask with that one. At 0
  // no training window pairs a delayed stage's second frame with that stage as previous, and the
  // model answers there as if the stage were over (experiments/history.md, "Asking after a held entry").
  double label_delay_rule_previous = 0.0;
  int deflate_level = 1;  // zlib level of the frame store's images when they cannot be copied compressed, [1, 9]
  SplitOptions split;
  TripletOptions triplets;
  // (ours) The paper's dataset B: "a stage-specific question (several phrasings)". generic: each
  // sample's question is drawn from its stage's `questions` (phrasings that do not name the view);
  // stage_specific: from its `specific_questions` (phrasings about that stage's own anatomy).
  std::string b_questions = "generic";
  std::map<std::string, StageQA> dataset_b;  // stage name -> question phrasings and answer
  DatasetCOptions dataset_c;
  template <class V>
  void fields(V& v);

  // Every workflow stage has dataset B texts, no unknown stage names, no empty phrasing lists.
  // Throws Error naming `where` and the key.
  void check_against(const workflow::Workflow& wf, const std::string& where) const;
};

// Strict load: defaults <- file <- each --set assignment.
Recipe load_recipe(const std::filesystem::path& file, const std::vector<std::string>& sets = {});

// The file holding the recipe a dataset folder was built with: an icl folder's recipe.yaml, a dataset
// folder's config.yaml (its resolved recipe); empty when the folder holds neither.
std::filesystem::path dataset_recipe_file(const std::filesystem::path& dataset_dir);

// That recipe, loaded. Throws Error naming the folder when it holds neither file.
Recipe load_dataset_recipe(const std::filesystem::path& dataset_dir);

// Whether a test window of `stage` whose previous stage is `previous_stage` lies on the first frame of
// a stage whose training labels the recipe holds back there (label_delay_steps > 0): the rules score
// the stage before wrong there, and a model trained on the delayed labels answers it by design.
bool on_delayed_entry(const Recipe& recipe, const workflow::Workflow& wf, int stage, int previous_stage);

}  // namespace ragruss::dataset
