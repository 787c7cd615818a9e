#include <gtest/gtest.h>

#include <algorithm>
#include <set>

#include "dataset/synthetic.h"
#include "ragruss/core/error.h"
#include "ragruss/dataset/dataset.h"
#include "support/test_support.h"

namespace ragruss::dataset {
namespace {

struct Fixture {
  workflow::Workflow wf = workflow::Workflow::load_default();
  Recipe recipe = [] {
    Recipe r = load_recipe(test::source_dir() / "datasets/carotid.yaml");
    r.split.train_count = 2;
    r.split.test_count = 1;
    return r;
  }();
  DatasetIndex idx = [this] {
    std::vector<demo::SubjectFrames> d;
    for (const char* n : {"s1", "s2", "s3"}) d.push_back(testing::synthetic_subject(wf, n));
    return build_index(d, recipe, wf, 5);
  }();
};

using test::error_of;

TEST(Conversations, DatasetBSample) {
  Fixture fx;
  for (std::int64_t id : {0, 7, 15}) {
    const auto s = make_b_sample(fx.idx, id, fx.recipe, 5);
    validate_sample(s, "b", 0);
    const std::string stage = fx.idx.stage_names[fx.idx.frames[id].record.stage - 1];
    EXPECT_EQ(s["stage"], stage);
    EXPECT_EQ(s["image"][0], frame_image_name(id));
    EXPECT_EQ(s["conversations"][1]["value"], fx.recipe.dataset_b.at(stage).answer);
    const std::string q = s["conversations"][0]["value"];
    EXPECT_EQ(q.rfind("<image>\n", 0), 0u);
    const auto& qs = fx.recipe.dataset_b.at(stage).specific_questions;  // the shipped b_questions
    EXPECT_NE(std::find(qs.begin(), qs.end(), q.substr(8)), qs.end());
  }
  // Several phrasings are in use.
  std::set<std::string> questions;
  for (std::int64_t id = 0; id < static_cast<std::int64_t>(fx.idx.frames.size()); ++id)
    questions.insert(make_b_sample(fx.idx, id, fx.recipe, 5)["conversations"][0]["value"].get<std::string>());
  EXPECT_GE(questions.size(), 4u);
}

// The two readings of the paper's "stage-specific question": each stage's own phrasings (the shipped
// recipe, above) or generic ones; the answer and the frame are the same either way.
TEST(Conversations, DatasetBStageSpecificQuestions) {
  Fixture fx;
  ASSERT_EQ(fx.recipe.b_questions, "stage_specific");
  Recipe generic_recipe = fx.recipe;
  generic_recipe.b_questions = "generic";
  const Recipe& specific = fx.recipe;
  specific.check_against(fx.wf, "carotid.yaml");  // the shipped recipe carries both readings
  generic_recipe.check_against(fx.wf, "carotid.yaml");
  std::set<std::string> seen;
  for (std::int64_t id = 0; id < static_cast<std::int64_t>(fx.idx.frames.size()); ++id) {
    const auto g = make_b_sample(fx.idx, id, generic_recipe, 5), s = make_b_sample(fx.idx, id, specific, 5);
    const std::string stage = s["stage"];
    const auto& qs = specific.dataset_b.at(stage).specific_questions;
    const std::string q = s["conversations"][0]["value"].get<std::string>().substr(8);
    EXPECT_NE(std::find(qs.begin(), qs.end(), q), qs.end()) << stage;
    const auto& generic = specific.dataset_b.at(stage).questions;
    EXPECT_EQ(std::find(generic.begin(), generic.end(), q), generic.end()) << stage;
    const std::string gq = g["conversations"][0]["value"].get<std::string>().substr(8);
    EXPECT_NE(std::find(generic.begin(), generic.end(), gq), generic.end()) << stage;
    EXPECT_EQ(s["conversations"][1], g["conversations"][1]);
    EXPECT_EQ(s["image"], g["image"]);
    seen.insert(q);
  }
  // Different stages ask different questions.
  std::set<std::string> stages;
  for (std::int64_t id = 0; id < static_cast<std::int64_t>(fx.idx.frames.size()); ++id)
    stages.insert(fx.idx.stage_names[fx.idx.frames[id].record.stage - 1]);
  EXPECT_GE(seen.size(), stages.size());
}

TEST(Conversations, DatasetCSampleFollowsTheWorkflow) {
  Fixture fx;
  ASSERT_FALSE(fx.idx.train.empty());
  for (std::size_t e = 0; e < fx.idx.train.size(); ++e) {
    const auto s = make_c_sample(fx.idx, Split::train, e, fx.recipe, fx.wf, 5);
    validate_sample(s, "c", fx.recipe.dataset_c.contexts_k);
    const Window& w = fx.idx.train[e];
    const auto& conv = s["conversations"];
    ASSERT_EQ(conv.size(), 6u);
    EXPECT_EQ(conv[1]["value"], fx.wf.stage(w.stage).name);
    EXPECT_EQ(conv[3]["value"], fx.wf.stage(w.stage).explanation);
    EXPECT_EQ(conv[5]["value"], fx.wf.stage(w.stage).next_api);
    const std::string q1 = conv[0]["value"];
    EXPECT_EQ(q1.rfind("<image>\n<image>\n", 0), 0u);
    EXPECT_NE(q1.find(fx.wf.stage(w.previous_stage).name), std::string::npos) << q1;
    EXPECT_EQ(s["frames"][0], w.first_frame);
    EXPECT_EQ(s["frames"][1], w.last_frame);
    EXPECT_TRUE(s["contexts"].is_array() && s["contexts"].empty());
  }
}

TEST(Conversations, SchemaIsChecked) {
  Fixture fx;
  const auto good = make_c_sample(fx.idx, Split::train, 3, fx.recipe, fx.wf, 5);
  auto s = good;
  s["conversations"][0]["value"] = "no placeholders";
  EXPECT_NE(error_of([&] {
              validate_sample(s, "f:1", 2);
            }).find("f:1: conversations hold 0 <image> placeholders for 2 images"),
            std::string::npos);
  s = good;
  s["conversations"][1]["from"] = "human";
  EXPECT_NE(error_of([&] { validate_sample(s, "f:1", 2); }).find("conversations[1].from: expected \"gpt\""),
            std::string::npos);
  s = good;
  s.erase("id");
  EXPECT_THROW(validate_sample(s, "f:1", 2), Error);
  // Contexts: each two frames, a previous stage and its own QA with two images.
  s = good;
  const auto other = make_c_sample(fx.idx, Split::train, 9, fx.recipe, fx.wf, 5);
  const nlohmann::ordered_json ctx = make_context(other, 0.75);
  EXPECT_EQ(ctx["stage"], other["conversations"][1]["value"]);
  EXPECT_EQ(ctx["next_api"], other["conversations"][5]["value"]);
  s["contexts"].push_back(ctx);
  validate_sample(s, "f:1", 2);
  // The context is prompt text of the first human turn; only the sample's own answers are gpt turns.
  const PromptOptions prompt;
  const std::string task = task_description(fx.wf, prompt);
  const auto llava = to_llava(s, task, prompt);
  ASSERT_EQ(llava["image"].size(), 4u);
  EXPECT_EQ(llava["image"][0], other["image"][0]);
  EXPECT_EQ(llava["image"][2], good["image"][0]);
  ASSERT_EQ(llava["conversations"].size(), 6u);
  const std::string first = llava["conversations"][0]["value"];
  EXPECT_EQ(first.rfind(task, 0), 0u);
  EXPECT_NE(first.find("Stage: " + ctx["stage"].get<std::string>() + "."), std::string::npos);
  EXPECT_EQ(llava["conversations"][1]["value"], good["conversations"][1]["value"]);
  validate_sample(llava, "llava", 0);
  // k above the contexts present is one clear error.
  EXPECT_NE(error_of([&] { build_prompt(s, 2, task, prompt); }).find("k = 2 contexts asked for, the sample holds 1"),
            std::string::npos);
  s["contexts"].push_back(ctx);
  s["contexts"].push_back(ctx);
  EXPECT_NE(error_of([&] { validate_sample(s, "f:1", 2); }).find("3 contexts, at most 2"), std::string::npos);
  s["contexts"] = nlohmann::ordered_json::array({ctx});
  s["contexts"][0]["frames"] = nlohmann::ordered_json::array({1});
  EXPECT_NE(error_of([&] { validate_sample(s, "f:1", 2); }).find("contexts[0].frames: expected two frame ids"),
            std::string::npos);
  // A JSONL with a broken line names the line.
  test::TempDir dir;
  test::write_text(dir / "c.jsonl", good.dump() + "\n{not json\n");
  EXPECT_NE(error_of([&] { read_conversations(dir / "c.jsonl"); }).find("c.jsonl:2: not valid JSON"),
            std::string::npos);
  // B samples export with a plain string image, as stock LLaVA reads it.
  EXPECT_TRUE(to_llava(make_b_sample(fx.idx, 0, fx.recipe, 5), "", PromptOptions{})["image"].is_string());
}

TEST(Conversations, RefusesAGigabyteLineBeforeReadingIt) {
  test::TempDir tmp;
  const auto p = tmp / "c_train.jsonl";
  test::write_text(p, "");
  std::filesystem::resize_file(p, std::uintmax_t{1} << 30);  // sparse: one 1 GiB line
  const std::string e = error_of([&] { read_conversations(p); });
  EXPECT_NE(e.find("c_train.jsonl:1: line longer than 16777216 bytes"), std::string::npos) << e;
}

}  // namespace
}  // namespace ragruss::dataset
