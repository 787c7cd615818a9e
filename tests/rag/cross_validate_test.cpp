// Cross-validation's folds and summary (lib/rag/src/cross_validate.cpp).
#include "ragruss/rag/cross_validate.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "ragruss/core/error.h"
#include "ragruss/rag/database.h"

namespace ragruss::rag {
namespace {

TEST(CrossValidation, FoldsAreRoundRobinAndTheSummaryPoolsAndAverages) {
  const auto folds = subject_folds({"a", "b", "c", "d", "e"}, 2);
  EXPECT_EQ(folds, (std::vector<std::vector<std::string>>{{"a", "c", "e"}, {"b", "d"}}));
  EXPECT_THROW(subject_folds({"a", "b"}, 3), Error);
  EXPECT_THROW(subject_folds({"a", "b"}, 1), Error);
  // Fold 0: stage 1 2/2 top-1 hits (subject a), stage 2 0/1 (c). Fold 1: stage 1 0/1, stage 2 1/1.
  CrossValidation cv;
  cv.fold_subjects = {{"a", "c"}, {"b"}};
  cv.reports.push_back(topk_report(torch::tensor({1, 1, 2}, torch::kLong),
                                   torch::tensor({1, 2, 1, 1, 1, 2}, torch::kLong).view({3, 2}), {"x", "y"}, 2,
                                   {"a", "a", "c"}));
  cv.reports.push_back(topk_report(torch::tensor({1, 2}, torch::kLong),
                                   torch::tensor({2, 2, 2, 1}, torch::kLong).view({2, 2}), {"x", "y"}, 2, {"b", "b"}));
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
}  // namespace ragruss::rag
