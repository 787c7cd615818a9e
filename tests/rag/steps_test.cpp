// The retriever's file-level steps (lib/rag/src/steps.cpp): extra training datasets appended to the main one.
#include "ragruss/rag/steps.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <map>
#include <set>
#include <sstream>
#include <string>

#include "rag/synthetic.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/rag/database.h"
#include "support/test_support.h"

namespace ragruss::rag {
namespace {

using fixtures::synthetic;

RetrieverSplits splits_of(RetrieverData train, int subjects, const std::string& encoder_id) {
  RetrieverSplits s;
  s.stage_names = {"a", "b", "c", "d", "e", "f", "g", "h"};
  for (int i = 0; i < subjects; ++i) s.subjects.push_back("vol_" + std::to_string(i));
  s.features_encoder_id = encoder_id;
  for (std::int64_t i = 0; i < train.size(); ++i) {
    ContextItem it;
    it.id = "train_" + std::to_string(i);
    it.subject = s.subjects[static_cast<std::size_t>(train.subjects[i].item<std::int64_t>())];
    it.stage = static_cast<int>(train.stages[i].item<std::int64_t>());
    s.train_items.push_back(it);
  }
  s.train = std::move(train);
  return s;
}

TEST(ExtraTrainingData, AppendedSplitKeepsTripletsInsideEachDatasetAndSubjectsApart) {
  auto main = splits_of(synthetic(3, 2, 1), 3, "enc");
  const auto extra = splits_of(synthetic(2, 2, 2), 2, "enc");
  const std::int64_t n0 = main.train.size(), n1 = extra.train.size();
  const at::Tensor main_triplets = main.train.triplets.clone();
  append_training_split(main, extra, "runs/cohort/dataset");
  ASSERT_EQ(main.train.size(), n0 + n1);
  EXPECT_NO_THROW(main.train.validate("appended"));
  EXPECT_TRUE(torch::equal(main.train.inputs.slice(0, n0), extra.train.inputs));
  EXPECT_TRUE(torch::equal(main.train.stages.slice(0, n0), extra.train.stages));
  EXPECT_TRUE(torch::equal(main.train.subjects.slice(0, n0), extra.train.subjects + 3));
  // The main rows' triplets are unchanged; the extra rows' point at extra rows, shifted by n0.
  EXPECT_TRUE(torch::equal(main.train.triplets.slice(0, 0, n0), main_triplets));
  EXPECT_TRUE(torch::equal(main.train.triplets.slice(0, n0), extra.train.triplets + n0));
  EXPECT_GE(main.train.triplets.slice(0, n0).min().item<std::int64_t>(), n0);
  EXPECT_EQ(main.subjects, (std::vector<std::string>{"vol_0", "vol_1", "vol_2", "runs/cohort/dataset/vol_0",
                                                     "runs/cohort/dataset/vol_1"}));
  ASSERT_EQ(main.train_items.size(), static_cast<std::size_t>(n0 + n1));
  EXPECT_EQ(main.train_items[0].source, "");
  const auto& last = main.train_items.back();
  EXPECT_EQ(last.source, "runs/cohort/dataset");
  EXPECT_EQ(last.subject, "runs/cohort/dataset/vol_1");
  EXPECT_EQ(last.id, "train_" + std::to_string(n1 - 1));
  // The item's source survives a database round trip; the main dataset's items carry none.
  test::TempDir tmp;
  ContextDatabase(torch::randn({n0 + n1, 4}), main.train_items).save(tmp / "db");
  const auto db = ContextDatabase::load(tmp / "db");
  EXPECT_EQ(db.items().back().source, "runs/cohort/dataset");
  EXPECT_EQ(db.items().front().source, "");
  std::istringstream lines(read_text_file(tmp / "db/items.jsonl"));
  std::int64_t with_source = 0;
  for (std::string line; std::getline(lines, line);) with_source += line.find("\"source\"") != std::string::npos;
  EXPECT_EQ(with_source, n1);

  // Another encoder, another width, other triplet counts, an empty split: one clear error each.
  auto expect_error = [&](RetrieverSplits bad, const std::string& what) {
    auto into = splits_of(synthetic(3, 2, 1), 3, "enc");
    try {
      append_training_split(into, bad, "x");
      ADD_FAILURE() << "no error for " << what;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  expect_error(splits_of(synthetic(2, 2, 2), 2, "other"), "another encoder");
  auto wide = splits_of(synthetic(2, 2, 2), 2, "enc");
  wide.train.inputs = torch::cat({wide.train.inputs, wide.train.inputs}, 1);
  expect_error(wide, "input width");
  auto fewer = splits_of(synthetic(2, 2, 2), 2, "enc");
  fewer.train.triplets = fewer.train.triplets.slice(1, 0, 2).contiguous();
  expect_error(fewer, "triplets per entry");
  auto names = splits_of(synthetic(2, 2, 2), 2, "enc");
  names.stage_names[0] = "z";
  expect_error(names, "stage_names");
  RetrieverSplits empty = splits_of(synthetic(2, 2, 2), 2, "enc");
  empty.train = RetrieverData{};
  expect_error(empty, "training split is empty");
}

TEST(CrossFitting, FoldsDealTheSortedSubjectsAndEveryOneIsHeldOutOnce) {
  const std::vector<std::string> subjects = {"vol_3", "vol_0", "vol_2", "vol_1", "vol_4", "vol_0"};
  EXPECT_EQ(holdout_subjects(subjects, 2, 0), (std::vector<std::string>{"vol_0", "vol_2", "vol_4"}));
  EXPECT_EQ(holdout_subjects(subjects, 2, 1), (std::vector<std::string>{"vol_1", "vol_3"}));
  std::vector<std::string> all;
  for (int f = 0; f < 4; ++f)
    for (const auto& name : holdout_subjects(subjects, 4, f)) all.push_back(name);
  std::sort(all.begin(), all.end());
  EXPECT_EQ(all, (std::vector<std::string>{"vol_0", "vol_1", "vol_2", "vol_3", "vol_4"}));
  EXPECT_THROW(holdout_subjects(subjects, 2, 2), Error);
  EXPECT_THROW(holdout_subjects(subjects, 1, 0), Error);
  EXPECT_THROW(holdout_subjects({"vol_0"}, 2, 0), Error);
}

TEST(CrossFitting, KeptRowsKeepTheirTripletsInsideTheKeptRows) {
  auto splits = splits_of(synthetic(4, 3, 5), 4, "enc");
  const std::int64_t n = splits.train.size(), k = splits.train.triplets.size(1);
  std::vector<char> keep(static_cast<std::size_t>(n));
  std::vector<std::int64_t> kept;
  for (std::int64_t i = 0; i < n; ++i) {
    keep[static_cast<std::size_t>(i)] = splits.train_items[static_cast<std::size_t>(i)].subject != "vol_1";
    if (keep[static_cast<std::size_t>(i)]) kept.push_back(i);
  }
  const auto before = splits;
  const std::int64_t orphaned = keep_training_rows(splits, keep);
  ASSERT_EQ(splits.train.size() + orphaned, static_cast<std::int64_t>(kept.size()));
  EXPECT_NO_THROW(splits.train.validate("kept"));
  ASSERT_EQ(splits.train_items.size(), static_cast<std::size_t>(splits.train.size()));
  for (const auto& it : splits.train_items) EXPECT_NE(it.subject, "vol_1");
  // Row by row the inputs, stages and items are the kept rows', and every triplet of a kept anchor is
  // one of its own triplets that names kept rows only, renumbered.
  std::map<std::string, std::int64_t> new_row;
  for (std::int64_t i = 0; i < splits.train.size(); ++i)
    new_row[splits.train_items[static_cast<std::size_t>(i)].id] = i;
  for (std::int64_t i = 0; i < splits.train.size(); ++i) {
    const std::int64_t old = std::stoll(splits.train_items[static_cast<std::size_t>(i)].id.substr(6));
    EXPECT_TRUE(torch::equal(splits.train.inputs[i], before.train.inputs[old]));
    EXPECT_EQ(splits.train.stages[i].item<std::int64_t>(), before.train.stages[old].item<std::int64_t>());
    std::set<std::pair<std::int64_t, std::int64_t>> own;
    for (std::int64_t j = 0; j < k; ++j) {
      const auto p = before.train.triplets[old][j][0].item<std::int64_t>();
      const auto q = before.train.triplets[old][j][1].item<std::int64_t>();
      const auto ip = new_row.find("train_" + std::to_string(p)), iq = new_row.find("train_" + std::to_string(q));
      if (ip != new_row.end() && iq != new_row.end()) own.insert({ip->second, iq->second});
    }
    for (std::int64_t j = 0; j < k; ++j)
      EXPECT_TRUE(own.count(
          {splits.train.triplets[i][j][0].item<std::int64_t>(), splits.train.triplets[i][j][1].item<std::int64_t>()}))
          << "row " << i << " triplet " << j;
  }
  // An anchor whose every triplet names a dropped row is dropped too.
  auto lonely = splits_of(synthetic(2, 2, 6), 2, "enc");
  std::vector<char> keep_first(static_cast<std::size_t>(lonely.train.size()), 0);
  keep_first[0] = 1;
  EXPECT_EQ(keep_training_rows(lonely, keep_first), 1);
  EXPECT_EQ(lonely.train.size(), 0);
}

}  // namespace
}  // namespace ragruss::rag
