#include "ragruss/dataset/recipe.h"

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/workflow/workflow.h"

namespace ragruss::dataset {

using config::between;
using config::one_of;
using config::required;

template <class V>
void SplitOptions::fields(V& v) {
  v("train_count", train_count, between(0, 100000));
  v("test_count", test_count, between(0, 100000));
  v("train_subjects", train_subjects);
  v("test_subjects", test_subjects);
}

template <class V>
void TripletOptions::fields(V& v) {
  v("per_entry", per_entry, between(1, 10000));
  v("adjacent_negative_fraction", adjacent_negative_fraction, config::unit_interval());
  v("boundary_fraction", boundary_fraction, config::unit_interval());
  v("boundary_steps", boundary_steps, between(1, 1000));
}

template <class V>
void StageQA::fields(V& v) {
  v("questions", questions, required);
  v("specific_questions", specific_questions);
  v("answer", answer, required);
}

template <class V>
void DatasetCOptions::fields(V& v) {
  v("stage_questions", stage_questions, required);
  v("explanation_questions", explanation_questions, required);
  v("api_questions", api_questions, required);
  v("no_previous_stage", no_previous_stage);
  v("contexts_k", contexts_k, between(0, 64));
}

template <class V>
void Recipe::fields(V& v) {
  v("format", format, one_of({kRecipeFormat}));
  v("format_version", format_version, between(kRecipeFormatVersion, kRecipeFormatVersion));
  v("name", name);
  v("workflow", workflow);
  v("seed", seed);
  v("window_frames", window_frames, between(2, 1000));
  v("start_windows", start_windows);
  v("label_delay_steps", label_delay_steps);
  v("label_delay_rule_previous", label_delay_rule_previous, config::unit_interval());
  v("deflate_level", deflate_level, between(1, 9));
  v("split", split);
  v("triplets", triplets);
  v("b_questions", b_questions, one_of({"generic", "stage_specific"}));
  v("dataset_b", dataset_b, required);
  v("dataset_c", dataset_c, required);
}

template void Recipe::fields<config::detail::Reader>(config::detail::Reader&);
template void Recipe::fields<config::detail::Writer>(config::detail::Writer&);

void Recipe::check_against(const workflow::Workflow& wf, const std::string& where) const {
  for (const auto& [name, qa] : dataset_b) {
    RAGRUSS_CHECK(wf.find_stage(name) > 0,
                  where << ": dataset_b." << name << ": unknown stage (known stages: " << wf.stage_list() << ")");
    RAGRUSS_CHECK(!qa.questions.empty(), where << ": dataset_b." << name << ".questions: needs at least one phrasing");
    for (std::size_t i = 0; i < qa.questions.size(); ++i)
      RAGRUSS_CHECK(!qa.questions[i].empty(), where << ": dataset_b." << name << ".questions[" << i << "]: empty");
    for (std::size_t i = 0; i < qa.specific_questions.size(); ++i)
      RAGRUSS_CHECK(!qa.specific_questions[i].empty(),
                    where << ": dataset_b." << name << ".specific_questions[" << i << "]: empty");
    RAGRUSS_CHECK(b_questions != "stage_specific" || !qa.specific_questions.empty(),
                  where << ": dataset_b." << name
                        << ".specific_questions: needs at least one phrasing (b_questions is stage_specific)");
    RAGRUSS_CHECK(!qa.answer.empty(), where << ": dataset_b." << name << ".answer: empty");
  }
  for (int s = 1; s <= wf.stage_count(); ++s)
    RAGRUSS_CHECK(dataset_b.count(wf.stage(s).name),
                  where << ": dataset_b: stage " << s << " \"" << wf.stage(s).name << "\" has no questions and answer");
  auto check_list = [&](const char* key, const std::vector<std::string>& list) {
    RAGRUSS_CHECK(!list.empty(), where << ": dataset_c." << key << ": needs at least one phrasing");
    for (std::size_t i = 0; i < list.size(); ++i)
      RAGRUSS_CHECK(!list[i].empty(), where << ": dataset_c." << key << "[" << i << "]: empty");
  };
  for (const auto& [name, steps] : label_delay_steps) {
    RAGRUSS_CHECK(wf.find_stage(name) > 0, where << ": label_delay_steps." << name
                                                 << ": unknown stage (known stages: " << wf.stage_list() << ")");
    RAGRUSS_CHECK(steps >= 0 && steps <= 100,
                  where << ": label_delay_steps." << name << ": " << steps << " steps, expected 0 to 100");
  }
  check_list("stage_questions", dataset_c.stage_questions);
  check_list("explanation_questions", dataset_c.explanation_questions);
  check_list("api_questions", dataset_c.api_questions);
  for (const auto& list : {split.train_subjects, split.test_subjects})
    for (std::size_t i = 0; i < list.size(); ++i)
      for (std::size_t j = 0; j < i; ++j)
        RAGRUSS_CHECK(list[i] != list[j], where << ": split: subject \"" << list[i] << "\" is listed twice");
  for (const auto& a : split.train_subjects)
    for (const auto& b : split.test_subjects)
      RAGRUSS_CHECK(a != b, where << ": split: subject \"" << a << "\" is in both train_subjects and test_subjects");
}

Recipe load_recipe(const std::filesystem::path& file, const std::vector<std::string>& sets) {
  RAGRUSS_CHECK(std::filesystem::exists(file), file.string() << ": recipe not found");
  Recipe r;
  config::read(config::load_document(file, sets), r);
  return r;
}

std::filesystem::path dataset_recipe_file(const std::filesystem::path& dataset_dir) {
  for (const char* name : {"recipe.yaml", "config.yaml"})
    if (std::filesystem::exists(dataset_dir / name)) return dataset_dir / name;
  return {};
}

Recipe load_dataset_recipe(const std::filesystem::path& dataset_dir) {
  const std::filesystem::path file = dataset_recipe_file(dataset_dir);
  RAGRUSS_CHECK(!file.empty(), dataset_dir.string() << ": holds neither recipe.yaml nor config.yaml (not a folder of "
                                                    << "ragruss dataset or icl)");
  return load_recipe(file);
}

bool on_delayed_entry(const Recipe& recipe, const workflow::Workflow& wf, int stage, int previous_stage) {
  if (stage <= 0 || stage == previous_stage) return false;
  for (const auto& [name, steps] : recipe.label_delay_steps)
    if (steps > 0 && wf.find_stage(name) == stage) return true;
  return false;
}

}  // namespace ragruss::dataset
