// Retrieval Top@k scoring and cross-validation's summary (lib/eval/src/topk.cpp, cross_validation.cpp).
#include "ragruss/eval/topk.h"

#include <gtest/gtest.h>

#include <cmath>

#include "ragruss/core/error.h"

namespace ragruss::eval {
namespace {

TEST(TopkReport, PerStageAndAverage) {
  // Stage 1: 2 queries, one top-1 hit, both top-2 hits. Stage 2: 1 query, top-2 hit only.
  const std::vector<int> qs = {1, 1, 2};
  const std::vector<std::vector<int>> rs = {{1, 2}, {2, 1}, {1, 2}};
  const auto r = topk_report(qs, rs, {"a", "b"}, 2);
  EXPECT_DOUBLE_EQ(r.hit_rate[0][0], 0.5);
  EXPECT_DOUBLE_EQ(r.hit_rate[1][0], 1.0);
  EXPECT_DOUBLE_EQ(r.hit_rate[0][1], 0.0);
  EXPECT_DOUBLE_EQ(r.hit_rate[1][1], 1.0);
  EXPECT_DOUBLE_EQ(r.average[0], 0.25);
  EXPECT_DOUBLE_EQ(r.average[1], 1.0);
  EXPECT_EQ(r.confusion[0][1], 1);
  const auto j = r.to_json();
  EXPECT_DOUBLE_EQ(j["per_stage"]["a"]["top1"].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(j["average"]["top2"].get<double>(), 1.0);
  EXPECT_FALSE(j.contains("per_subject"));
  // With the queries' subjects: each subject's share of every stage.
  const auto ru = topk_report(qs, rs, {"a", "b"}, 2, {"s2", "s1", "s2"});
  ASSERT_EQ(ru.subjects, (std::vector<std::string>{"s2", "s1"}));
  EXPECT_DOUBLE_EQ(ru.hit_rate[0][0], 0.5);  // pooled numbers unchanged
  const auto ju = ru.to_json();
  EXPECT_DOUBLE_EQ(ju["per_subject"]["s2"]["a"]["top1"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(ju["per_subject"]["s1"]["a"]["top1"].get<double>(), 0.0);
  EXPECT_DOUBLE_EQ(ju["per_subject"]["s1"]["a"]["top2"].get<double>(), 1.0);
  EXPECT_EQ(ju["per_subject"]["s2"]["b"]["queries"].get<int>(), 1);
  EXPECT_DOUBLE_EQ(ju["per_subject"]["s2"]["b"]["top2"].get<double>(), 1.0);
  EXPECT_FALSE(ju["per_subject"]["s1"].contains("b"));  // no queries of that stage
  const std::string md = ru.to_markdown("t");
  EXPECT_NE(md.find("| a | 1 / 1 | 0 / 1 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| b | 0 / 1 | - |"), std::string::npos) << md;
  EXPECT_THROW(topk_report(qs, rs, {"a", "b"}, 2, {"s1"}), Error);
  EXPECT_THROW(topk_report(qs, {{1, 2}, {2, 1}}, {"a", "b"}, 2), Error);  // a row per query
  EXPECT_THROW(topk_report(qs, {{1}, {2}, {1}}, {"a", "b"}, 2), Error);   // kmax per row
  EXPECT_THROW(topk_report({3, 1, 2}, rs, {"a", "b"}, 2), Error);         // stage out of range
  EXPECT_EQ(r.confusion_csv(), "query_stage,\"a\",\"b\"\n\"a\",1,1\n\"b\",1,0\n");
}

TEST(CrossValidation, FoldsAreRoundRobinAndTheSummaryPoolsAndAverages) {
  const auto folds = subject_folds({"a", "b", "c", "d", "e"}, 2);
  EXPECT_EQ(folds, (std::vector<std::vector<std::string>>{{"a", "c", "e"}, {"b", "d"}}));
  EXPECT_THROW(subject_folds({"a", "b"}, 3), Error);
  EXPECT_THROW(subject_folds({"a", "b"}, 1), Error);
  // Fold 0: stage 1 2/2 top-1 hits (subject a), stage 2 0/1 (c). Fold 1: stage 1 0/1, stage 2 1/1.
  CrossValidation cv;
  cv.fold_subjects = {{"a", "c"}, {"b"}};
  cv.reports.push_back(topk_report({1, 1, 2}, {{1, 2}, {1, 1}, {1, 2}}, {"x", "y"}, 2, {"a", "a", "c"}));
  cv.reports.push_back(topk_report({1, 2}, {{2, 2}, {2, 1}}, {"x", "y"}, 2, {"b", "b"}));
  const auto j = cv.summary();
  EXPECT_DOUBLE_EQ(j["folds"][0]["average"]["top1"].get<double>(), 0.5);     // (1 + 0) / 2
  EXPECT_DOUBLE_EQ(j["folds"][1]["average"]["top1"].get<double>(), 0.5);     // (0 + 1) / 2
  EXPECT_DOUBLE_EQ(j["mean"]["per_stage"]["x"]["top1"].get<double>(), 0.5);  // mean of 1 and 0
  EXPECT_NEAR(j["mean"]["per_stage"]["x"]["top1_sd"].get<double>(), std::sqrt(0.5), 1e-12);
  EXPECT_EQ(j["pooled"]["per_stage"]["x"]["queries"].get<int>(), 3);
  EXPECT_DOUBLE_EQ(j["pooled"]["per_stage"]["x"]["top1"].get<double>(), 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(j["pooled"]["per_stage"]["y"]["top1"].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(j["pooled"]["per_stage"]["x"]["top2"].get<double>(), 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(j["pooled"]["average"]["top1"].get<double>(), (2.0 / 3.0 + 0.5) / 2);
  EXPECT_EQ(j["per_subject"]["a"]["fold"].get<int>(), 0);
  EXPECT_EQ(j["per_subject"]["b"]["fold"].get<int>(), 1);
  EXPECT_EQ(j["per_subject"]["c"]["y"]["top2"].get<int>(), 1);
  EXPECT_FALSE(j["per_subject"]["c"].contains("x"));
  const std::string md = cv.to_markdown();
  EXPECT_NE(md.find("| x | 3 | 50.0 +- 70.7 | 50.0 +- 70.7 | 66.7 | 66.7 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| 1 | b | 50.0 | 50.0 | x (0.0) |"), std::string::npos) << md;
  EXPECT_NE(md.find("| a | 0 | 2/2 | |"), std::string::npos) << md;
}

}  // namespace
}  // namespace ragruss::eval
