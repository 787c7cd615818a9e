#include <gtest/gtest.h>

#include <set>

#include "dataset/synthetic.h"
#include "ragruss/core/error.h"
#include "ragruss/dataset/dataset.h"
#include "support/test_support.h"

namespace ragruss::dataset {
namespace {

Recipe test_recipe(int train, int test) {
  Recipe r = load_recipe(test::source_dir() / "datasets/carotid.yaml");
  r.split.train_count = train;
  r.split.test_count = test;
  return r;
}

std::vector<demo::SubjectFrames> synthetic_demos(const workflow::Workflow& wf, int n) {
  std::vector<demo::SubjectFrames> v;
  for (int i = n - 1; i >= 0; --i) v.push_back(testing::synthetic_subject(wf, "vol_" + std::to_string(100 + i), i % 2));
  return v;
}

using test::error_of;

TEST(Split, CountsListsAndErrors) {
  const std::vector<std::string> subjects = {"a", "b", "c", "d", "e"};
  SplitOptions o;
  o.train_count = 3;
  o.test_count = 2;
  const auto s1 = resolve_split(subjects, o, 7);
  EXPECT_EQ(std::count(s1.begin(), s1.end(), Split::test), 2);
  EXPECT_EQ(resolve_split(subjects, o, 7), s1);  // seeded
  o.test_subjects = {"b"};
  const auto s2 = resolve_split(subjects, o, 7);
  EXPECT_EQ(s2, (std::vector<Split>{Split::train, Split::test, Split::train, Split::train, Split::train}));
  o.train_subjects = {"a", "c"};
  const auto s3 = resolve_split(subjects, o, 7);
  EXPECT_EQ(s3[3], Split::unused);
  SplitOptions bad;
  bad.test_subjects = {"zz"};
  EXPECT_NE(error_of([&] { resolve_split(subjects, bad, 0); }).find("split.test_subjects[0]: unknown subject \"zz\""),
            std::string::npos);
  SplitOptions empty;
  empty.train_count = 5;
  empty.test_count = 0;
  EXPECT_NE(error_of([&] { resolve_split(subjects, empty, 0); }).find("the test split is empty"), std::string::npos);
  SplitOptions all_test;
  all_test.test_subjects = subjects;
  EXPECT_NE(error_of([&] { resolve_split(subjects, all_test, 0); }).find("the train split is empty"),
            std::string::npos);
  SplitOptions mismatch;  // defaults 28 + 4
  EXPECT_NE(error_of([&] { resolve_split(subjects, mismatch, 0); }).find("the demos hold 5"), std::string::npos);
}

TEST(Index, WindowsStagesAndNoLeakage) {
  const auto wf = workflow::Workflow::load_default();
  const auto demos = synthetic_demos(wf, 6);
  const Recipe recipe = test_recipe(4, 2);
  const DatasetIndex idx = build_index(demos, recipe, wf, 3);
  ASSERT_EQ(idx.subjects.size(), 6u);
  EXPECT_TRUE(std::is_sorted(idx.subjects.begin(), idx.subjects.end()));
  // Windows: L - N + 1 per scan; every frame stored once.
  long expected = 0, frames = 0;
  for (const auto& d : demos)
    for (const auto& s : d.scans) {
      expected += s.frame_count - recipe.window_frames + 1;
      frames += s.frame_count;
    }
  EXPECT_EQ(static_cast<long>(idx.train.size() + idx.test.size()), expected);
  EXPECT_EQ(static_cast<long>(idx.frames.size()), frames);
  for (const auto* split : {&idx.train, &idx.test})
    for (const auto& w : *split) {
      EXPECT_EQ(w.last_frame - w.first_frame, recipe.window_frames - 1);
      EXPECT_EQ(idx.frames[w.last_frame].record.stage, w.stage);
      EXPECT_EQ(idx.frames[w.last_frame - 1].record.stage, w.previous_stage);
      EXPECT_EQ(idx.frames[w.first_frame].subject, w.subject);
      EXPECT_EQ(idx.frames[w.last_frame].record.scan, w.scan);
      EXPECT_EQ(idx.api_names[w.next_api], wf.stage(w.stage).next_api);
    }
  std::set<int> test_subjects;
  for (std::size_t i = 0; i < idx.subjects.size(); ++i)
    if (idx.subject_split[i] == Split::test) test_subjects.insert(static_cast<int>(i));
  EXPECT_EQ(test_subjects.size(), 2u);
  for (const auto& w : idx.train) EXPECT_EQ(test_subjects.count(w.subject), 0u);
  for (const auto& w : idx.test) EXPECT_EQ(test_subjects.count(w.subject), 1u);
  ASSERT_EQ(idx.triplets.size(), idx.train.size() * 20);
  for (const auto& t : idx.triplets) {
    ASSERT_LT(t.positive, static_cast<std::int64_t>(idx.train.size()));
    ASSERT_LT(t.negative, static_cast<std::int64_t>(idx.train.size()));
  }
  // Same inputs in another order, same seed: the same index.
  auto shuffled = demos;
  std::reverse(shuffled.begin(), shuffled.end());
  const DatasetIndex again = build_index(shuffled, recipe, wf, 3);
  ASSERT_EQ(again.triplets.size(), idx.triplets.size());
  for (std::size_t i = 0; i < idx.triplets.size(); ++i) {
    EXPECT_EQ(again.triplets[i].positive, idx.triplets[i].positive);
    EXPECT_EQ(again.triplets[i].negative, idx.triplets[i].negative);
  }
}

TEST(Index, WindowLongerThanAScanIsAClearError) {
  const auto wf = workflow::Workflow::load_default();
  Recipe recipe = test_recipe(4, 2);
  recipe.window_frames = 7;  // the short scan has 6 frames
  const auto msg = error_of([&] { build_index(synthetic_demos(wf, 6), recipe, wf, 0); });
  EXPECT_NE(msg.find("scan 2 has 6 frames, shorter than the window (window_frames = 7)"), std::string::npos) << msg;
}

TEST(Index, StartWindowsAreTheClosedLoopsFirstQueries) {
  const auto wf = workflow::Workflow::load_default();
  const auto demos = synthetic_demos(wf, 6);
  Recipe recipe = test_recipe(4, 2);
  const DatasetIndex plain = build_index(demos, recipe, wf, 3);
  recipe.start_windows = true;
  const DatasetIndex idx = build_index(demos, recipe, wf, 3);
  const int n = recipe.window_frames;
  long starts = 0;
  for (const auto& d : demos)
    for (const auto& sc : d.scans)
      if (sc.offset_steps == 0) starts += std::min(n - 1, sc.frame_count);
  ASSERT_GT(starts, 0);
  EXPECT_EQ(static_cast<long>(idx.train.size() + idx.test.size()),
            static_cast<long>(plain.train.size() + plain.test.size()) + starts);
  EXPECT_EQ(idx.frames.size(), plain.frames.size());  // the same frames, more windows over them
  long first_steps = 0, clamped = 0;
  for (const auto* split : {&idx.train, &idx.test})
    for (const auto& w : *split) {
      EXPECT_EQ(idx.frames[w.last_frame].record.stage, w.stage);
      if (w.last_frame - w.first_frame == n - 1) continue;
      // A start window: the earlier frame is the scan's first, the current one of its first n - 1
      // steps, and only the very first has no previous stage.
      ++clamped;
      const auto& first = idx.frames[w.first_frame];
      EXPECT_EQ(first.record.step, 0);
      EXPECT_EQ(idx.frames[w.last_frame].record.scan, first.record.scan);
      if (w.first_frame == w.last_frame) {
        ++first_steps;
        EXPECT_EQ(w.previous_stage, 0);
      } else {
        EXPECT_EQ(w.previous_stage, idx.frames[w.last_frame - 1].record.stage);
      }
    }
  EXPECT_EQ(clamped, starts);
  long scans_from_start = 0;
  for (const auto& d : demos)
    for (const auto& sc : d.scans) scans_from_start += sc.offset_steps == 0;
  EXPECT_EQ(first_steps, scans_from_start);
  EXPECT_EQ(idx.triplets.size(), idx.train.size() * static_cast<std::size_t>(recipe.triplets.per_entry));
}

TEST(Index, LabelDelayHoldsTheStageBeforeAnEntryForItsFirstSteps) {
  // One scan's labels: entering stage 4 holds 3's stage and API for two frames (the third frame of 4
  // is a 4 again), entering 6 holds 5's for one; other entries are untouched.
  std::vector<int> delay = {0, 0, 0, 0, 2, 0, 1, 0, 0};
  std::vector<int> stages = {2, 3, 3, 4, 4, 4, 5, 5, 6, 6, 7, 8};
  std::vector<int> apis = {0, 0, 0, 1, 1, 1, 1, 1, 2, 2, 2, 3};
  apply_label_delay(delay, stages, apis);
  EXPECT_EQ(stages, (std::vector<int>{2, 3, 3, 3, 3, 4, 5, 5, 5, 6, 7, 8}));
  EXPECT_EQ(apis, (std::vector<int>{0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 3}));
  // A stage shorter than its delay is held throughout, and the next entry holds what the frame before
  // it is labelled.
  std::vector<int> s2 = {3, 4, 5, 5}, a2 = {0, 1, 1, 1};
  apply_label_delay({0, 0, 0, 0, 3, 1}, s2, a2);
  EXPECT_EQ(s2, (std::vector<int>{3, 3, 3, 5}));
  EXPECT_EQ(a2, (std::vector<int>{0, 0, 0, 1}));
  // A scan that starts inside a delayed stage has no entry to hold.
  std::vector<int> s3 = {4, 4, 5}, a3 = {1, 1, 1};
  apply_label_delay({0, 0, 0, 0, 2}, s3, a3);
  EXPECT_EQ(s3, (std::vector<int>{4, 4, 5}));

  const auto wf = workflow::Workflow::load_default();
  const auto demos = synthetic_demos(wf, 6);
  Recipe recipe = test_recipe(4, 2);
  const DatasetIndex plain = build_index(demos, recipe, wf, 3);
  recipe.label_delay_steps = {{"Transverse scan completed", 1}, {"Return completed", 1}};
  const DatasetIndex idx = build_index(demos, recipe, wf, 3);
  ASSERT_EQ(idx.train.size(), plain.train.size());
  ASSERT_EQ(idx.test.size(), plain.test.size());
  for (std::size_t i = 0; i < idx.test.size(); ++i) {  // the test split keeps the stage rules
    EXPECT_EQ(idx.test[i].stage, plain.test[i].stage);
    EXPECT_EQ(idx.test[i].previous_stage, plain.test[i].previous_stage);
  }
  long held = 0;
  for (std::size_t i = 0; i < idx.train.size(); ++i) {
    const Window& w = idx.train[i];
    const Window& p = plain.train[i];
    const auto& f = idx.frames;
    const bool enters = f[w.last_frame].record.scan == f[w.last_frame - 1].record.scan &&
                        f[w.last_frame - 1].record.stage != f[w.last_frame].record.stage;
    const int rule = f[w.last_frame].record.stage;
    EXPECT_EQ(rule, p.stage);  // the frames keep their own labels
    if (enters && (rule == 4 || rule == 6)) {
      ++held;
      EXPECT_EQ(w.stage, rule - 1);
      EXPECT_EQ(idx.api_names[w.next_api], wf.stage(rule - 1).next_api);
    } else {
      EXPECT_EQ(w.stage, p.stage) << i;
      EXPECT_EQ(w.next_api, p.next_api) << i;
    }
    if (p.previous_stage == 4 || p.previous_stage == 6) {
      // The window after a held frame names the held label as its previous stage.
      const bool prev_entered = f[w.last_frame - 2].record.stage != f[w.last_frame - 1].record.stage;
      EXPECT_EQ(w.previous_stage, prev_entered ? p.previous_stage - 1 : p.previous_stage) << i;
    }
  }
  EXPECT_GT(held, 0);
  ASSERT_EQ(idx.triplets.size(), plain.triplets.size());

  // label_delay_rule_previous: of the windows whose previous stage the delay moved, that share names the
  // rules' previous stage (the held entry's own) instead; every other label stays the delayed one.
  for (const double share : {1.0, 0.5}) {
    Recipe r = recipe;
    r.label_delay_rule_previous = share;
    const DatasetIndex mixed = build_index(demos, r, wf, 3);
    ASSERT_EQ(mixed.train.size(), idx.train.size());
    long moved = 0, kept = 0;
    for (std::size_t i = 0; i < idx.train.size(); ++i) {
      EXPECT_EQ(mixed.train[i].stage, idx.train[i].stage) << i;
      EXPECT_EQ(mixed.train[i].next_api, idx.train[i].next_api) << i;
      if (idx.train[i].previous_stage == plain.train[i].previous_stage) {
        EXPECT_EQ(mixed.train[i].previous_stage, idx.train[i].previous_stage) << i;
        continue;
      }
      const int prev = mixed.train[i].previous_stage;
      EXPECT_TRUE(prev == plain.train[i].previous_stage || prev == idx.train[i].previous_stage) << i;
      ++(prev == plain.train[i].previous_stage ? moved : kept);
    }
    EXPECT_GT(moved, 0);
    if (share == 1.0) EXPECT_EQ(kept, 0);
    if (share == 0.5) EXPECT_GT(kept, 0);
    for (std::size_t i = 0; i < idx.test.size(); ++i)
      EXPECT_EQ(mixed.test[i].previous_stage, plain.test[i].previous_stage) << i;
  }

  recipe.label_delay_steps = {{"Examine the heart", 1}};
  EXPECT_NE(
      error_of([&] { build_index(demos, recipe, wf, 3); }).find("label_delay_steps.Examine the heart: unknown stage"),
      std::string::npos);
  Recipe bad = load_recipe(test::source_dir() / "datasets/carotid.yaml", {"label_delay_steps.Return completed=-1"});
  EXPECT_NE(error_of([&] {
              bad.check_against(wf, "x.yaml");
            }).find("x.yaml: label_delay_steps.Return completed: -1 steps, expected 0 to 100"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              load_recipe(test::source_dir() / "datasets/carotid.yaml", {"label_delay_steps.Return completed=one"});
            }).find("label_delay_steps.Return completed: expected an integer"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              load_recipe(test::source_dir() / "datasets/carotid.yaml", {"label_delay_rule_previous=1.5"});
            }).find("label_delay_rule_previous"),
            std::string::npos);
}

TEST(Index, WorkflowMismatchIsAClearError) {
  const auto wf = workflow::Workflow::load_default();
  auto demos = synthetic_demos(wf, 6);
  demos[2].stage_names[0] = "Something else";
  EXPECT_NE(error_of([&] { build_index(demos, test_recipe(4, 2), wf, 0); }).find("other workflow stages"),
            std::string::npos);
}

TEST(Triplets, PositivesFromOtherVolumesNegativesFromOtherStages) {
  std::vector<TripletEntry> entries;
  for (int subject = 0; subject < 5; ++subject)
    for (int k = 0; k < 40; ++k) entries.push_back({1 + (k * 7 + subject) % 8, subject});
  TripletOptions o;
  const auto t = sample_triplets(entries, o, 11);
  ASSERT_EQ(t.size(), entries.size() * 20);
  std::set<int> negative_subjects_same;
  for (std::size_t i = 0; i < t.size(); ++i) {
    const auto& a = entries[i / 20];
    const auto& p = entries[t[i].positive];
    const auto& n = entries[t[i].negative];
    EXPECT_EQ(p.stage, a.stage);
    EXPECT_NE(p.subject, a.subject);
    EXPECT_NE(n.stage, a.stage);
    if (n.subject == a.subject) negative_subjects_same.insert(n.subject);
  }
  EXPECT_FALSE(negative_subjects_same.empty());  // negatives also come from the same volume
  const auto again = sample_triplets(entries, o, 11);
  for (std::size_t i = 0; i < t.size(); ++i) EXPECT_EQ(again[i].negative, t[i].negative);
  // Harder negatives: all from the adjacent stages.
  o.adjacent_negative_fraction = 1.0;
  const auto hard = sample_triplets(entries, o, 11);
  for (std::size_t i = 0; i < hard.size(); ++i)
    EXPECT_EQ(std::abs(entries[hard[i].negative].stage - entries[i / 20].stage), 1);
}

TEST(Triplets, BoundaryDistancesCountStepsToTheNearestStageChange) {
  const int none = TripletEntry::kNoBoundary;
  EXPECT_EQ(boundary_distances({1, 1, 1, 2, 2, 3}), (std::vector<int>{3, 2, 1, 1, 1, 1}));
  EXPECT_EQ(boundary_distances({4, 4, 4}), (std::vector<int>{none, none, none}));
  EXPECT_EQ(boundary_distances({}), std::vector<int>{});
}

TEST(Triplets, TransitionTripletsPairWindowsNearTheBoundaries) {
  // 5 subjects, each a run of 8 stages of 6 windows: distances 1, 2, 3, 3, 2, 1 within stages 2-7;
  // stages 1 and 8 have a boundary on one side only (6 ... 1 and 1 ... 6).
  std::vector<TripletEntry> entries;
  for (int subject = 0; subject < 5; ++subject) {
    std::vector<int> stages;
    for (int stage = 1; stage <= 8; ++stage)
      for (int k = 0; k < 6; ++k) stages.push_back(stage);
    const auto d = boundary_distances(stages);
    for (std::size_t k = 0; k < stages.size(); ++k) entries.push_back({stages[k], subject, d[k]});
  }
  TripletOptions off;
  const auto plain = sample_triplets(entries, off, 3);
  // Off, the distances change nothing; on, the entries away from a boundary keep their draws.
  auto flat = entries;
  for (auto& e : flat) e.boundary_distance = TripletEntry::kNoBoundary;
  const auto plain_flat = sample_triplets(flat, off, 3);
  TripletOptions on;
  on.boundary_fraction = 1.0;
  on.boundary_steps = 2;
  const auto hard = sample_triplets(entries, on, 3);
  ASSERT_EQ(hard.size(), plain.size());
  std::size_t near_anchors = 0;
  for (std::size_t i = 0; i < hard.size(); ++i) {
    EXPECT_EQ(plain[i].positive, plain_flat[i].positive);
    EXPECT_EQ(plain[i].negative, plain_flat[i].negative);
    const auto& a = entries[i / 20];
    const auto& p = entries[static_cast<std::size_t>(hard[i].positive)];
    const auto& n = entries[static_cast<std::size_t>(hard[i].negative)];
    if (a.boundary_distance > 2) {
      EXPECT_EQ(hard[i].positive, plain[i].positive);
      EXPECT_EQ(hard[i].negative, plain[i].negative);
      continue;
    }
    ++near_anchors;
    EXPECT_EQ(p.stage, a.stage);
    EXPECT_NE(p.subject, a.subject);
    EXPECT_LE(p.boundary_distance, 2);
    EXPECT_EQ(std::abs(n.stage - a.stage), 1);
    EXPECT_NE(n.subject, a.subject);
    EXPECT_LE(n.boundary_distance, 2);
  }
  EXPECT_EQ(near_anchors, 5u * (6 * 4 + 2 * 2) * 20);  // per subject 4 near windows a stage, 2 in stages 1 and 8
  // Half on: some of a near anchor's triplets are transition triplets, some are the plain draws.
  on.boundary_fraction = 0.5;
  const auto half = sample_triplets(entries, on, 3);
  std::size_t same = 0, near_rows = 0;
  for (std::size_t i = 0; i < half.size(); ++i) {
    if (entries[i / 20].boundary_distance > 2) continue;
    ++near_rows;
    same += half[i].positive == plain[i].positive && half[i].negative == plain[i].negative;
  }
  EXPECT_GT(same, near_rows / 4);
  EXPECT_LT(same, 3 * near_rows / 4);
}

TEST(Triplets, StageFromOneVolumeOnlyIsAClearError) {
  std::vector<TripletEntry> entries = {{1, 0}, {1, 1}, {2, 0}, {2, 0}};
  const auto msg = error_of([&] { sample_triplets(entries, TripletOptions{}, 0); });
  EXPECT_NE(msg.find("every training entry of stage 2 comes from one subject"), std::string::npos) << msg;
}

TEST(Recipe, BadRecipesNameTheKey) {
  const auto wf = workflow::Workflow::load_default();
  test::TempDir dir;
  const std::string base = test::source_dir() / "datasets/carotid.yaml";
  EXPECT_NE(error_of([&] { load_recipe(base, {"window_frames=1"}); }).find("window_frames: value 1 is out of range"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_recipe(base, {"triplets.bogus=1"}); }).find("triplets.bogus"), std::string::npos);
  EXPECT_NE(error_of([&] { load_recipe(base, {"triplets.boundary_fraction=1.5"}); }).find("triplets.boundary_fraction"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_recipe(base, {"triplets.boundary_steps=0"}); }).find("triplets.boundary_steps"),
            std::string::npos);
  Recipe r = load_recipe(base);
  r.dataset_b.erase("Return completed");
  EXPECT_NE(
      error_of([&] { r.check_against(wf, "x.yaml"); }).find("x.yaml: dataset_b: stage 6 \"Return completed\" has no"),
      std::string::npos);
  Recipe u = load_recipe(base);
  u.dataset_b["Examine the heart"] = u.dataset_b.begin()->second;
  EXPECT_NE(error_of([&] { u.check_against(wf, "x.yaml"); }).find("dataset_b.Examine the heart: unknown stage"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_recipe(dir / "none.yaml"); }).find("recipe not found"), std::string::npos);
  EXPECT_NE(error_of([&] { load_recipe(base, {"b_questions=specific"}); }).find("b_questions"), std::string::npos);
  Recipe s = load_recipe(base, {"b_questions=stage_specific"});
  s.dataset_b.at("Return completed").specific_questions.clear();
  EXPECT_NE(error_of([&] {
              s.check_against(wf, "x.yaml");
            }).find("x.yaml: dataset_b.Return completed.specific_questions: needs at least one phrasing"),
            std::string::npos);
  s.b_questions = "generic";  // the generic reading does not need them
  s.check_against(wf, "x.yaml");
}

}  // namespace
}  // namespace ragruss::dataset
