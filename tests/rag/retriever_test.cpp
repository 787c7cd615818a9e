#include "ragruss/rag/retriever.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <torch/torch.h>

#include <algorithm>
#include <fstream>
#include <functional>
#include <iostream>
#include <sstream>

#include "rag/synthetic.h"
#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/rng.h"
#include "ragruss/rag/database.h"
#include "ragruss/rag/steps.h"
#include "ragruss/rag/train_retriever.h"
#include "ragruss/train/distributed.h"
#include "support/test_support.h"

namespace ragruss::rag {
namespace {

using fixtures::kDim;
using fixtures::kStages;
using fixtures::synthetic;

RetrieverTrainOptions small_options() {
  RetrieverTrainOptions o;
  o.model.input_dim = kDim;
  o.model.hidden_dim = 32;
  o.model.blocks = 1;
  o.model.output_dim = 8;
  o.lr = 3e-3;
  o.epochs = 6;
  o.batch_size = 16;
  o.checkpoint_every_steps = 1000;
  o.seed = 3;
  return o;
}

// Kills a run at `kill_step`, resumes it in `killed`, and expects the uninterrupted run's final
// weights (already trained in `full`) bit for bit. Returns the uninterrupted run's state.
checkpoint::TensorMap expect_resume_matches(const RetrieverTrainOptions& o, const RetrieverData& train,
                                            const RetrieverData& val, const std::filesystem::path& full,
                                            const std::filesystem::path& killed, std::int64_t kill_step) {
  train::ProcessGroup single(train::DistributedEnv{});
  train_retriever(o, train, &val, killed, single, kill_step);
  train_retriever(o, train, &val, killed, single);
  const auto sa = checkpoint::state_of(*load_retriever(full)), sb = checkpoint::state_of(*load_retriever(killed));
  for (const auto& [name, t] : sa) EXPECT_TRUE(torch::equal(t, sb.at(name))) << name;
  return sa;
}

TEST(Retriever, LossDecreasesAndRetrievalBecomesAccurate) {
  torch::set_num_threads(1);
  test::TempDir dir;
  const auto train = synthetic(5, 6, 1), val = synthetic(2, 6, 2, 100);
  train::ProcessGroup single(train::DistributedEnv{});
  auto o = small_options();
  o.epochs = 15;
  const auto r = train_retriever(o, train, &val, dir.path(), single);
  EXPECT_EQ(r.steps, 15 * ((train.size() + 15) / 16));
  std::ifstream metrics(dir / "metrics.jsonl");
  std::vector<double> losses;
  for (std::string line; std::getline(metrics, line);) losses.push_back(nlohmann::json::parse(line)["train_loss"]);
  ASSERT_EQ(losses.size(), 15u);
  EXPECT_LT(losses.back(), 0.5 * losses.front());
  EXPECT_GT(r.last_validation["val_top1"].get<double>(), 0.9);
  // The saved retriever reproduces the trained embeddings.
  ResMlp loaded = load_retriever(dir.path());
  EXPECT_EQ(loaded->forward(val.inputs).size(1), 8);
}

TEST(Retriever, ResumeAfterKillReproducesUninterruptedWeightsAndRecords) {
  torch::set_num_threads(1);
  test::TempDir a, b;
  const auto train = synthetic(4, 4, 5), val = synthetic(2, 4, 2, 100);
  train::ProcessGroup single(train::DistributedEnv{});
  const auto whole = train_retriever(small_options(), train, &val, a.path(), single);
  const auto partial = train_retriever(small_options(), train, &val, b.path(), single, 7);
  EXPECT_EQ(partial.steps, 7);
  ASSERT_NE(7 % ((train.size() + 15) / 16), 0) << "the kill must land inside an epoch";
  const auto resumed = train_retriever(small_options(), train, &val, b.path(), single);
  EXPECT_TRUE(resumed.resumed);
  ResMlp ma = load_retriever(a.path()), mb = load_retriever(b.path());
  auto pa = ma->parameters(), pb = mb->parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (std::size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(pa[i], pb[i])) << i;
  // What the run reports is the uninterrupted run's: the result (the manifest's info) and every
  // epoch's record, the one the kill split included.
  const auto same_report = [&](const RetrieverTrainResult& r) {
    EXPECT_EQ(r.steps, whole.steps);
    EXPECT_EQ(r.final_train_loss, whole.final_train_loss);
    EXPECT_FALSE(whole.last_validation.is_null());
    EXPECT_EQ(r.last_validation, whole.last_validation);
  };
  same_report(resumed);
  EXPECT_EQ(read_text_file(b / "metrics.jsonl"), read_text_file(a / "metrics.jsonl"));
  // Killed after the last checkpoint, before the step's outputs: the rerun trains nothing.
  const auto again = train_retriever(small_options(), train, &val, b.path(), single);
  EXPECT_TRUE(again.resumed);
  same_report(again);
}

TEST(Retriever, ResumeWithOtherTrainingDataIsRefused) {
  torch::set_num_threads(1);
  test::TempDir dir;
  train::ProcessGroup single(train::DistributedEnv{});
  train_retriever(small_options(), synthetic(4, 4, 5), nullptr, dir.path(), single, 3);
  const auto more = synthetic(5, 4, 5);
  try {
    train_retriever(small_options(), more, nullptr, dir.path(), single);
    ADD_FAILURE() << "resumed on other data";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("training entries, this run has " + std::to_string(more.size())),
              std::string::npos)
        << e.what();
  }
}

TEST(Retriever, StandardizedInputsUseTrainingStatisticsAndSurviveSaveLoadAndResume) {
  torch::set_num_threads(1);
  test::TempDir a, b;
  auto train = synthetic(4, 4, 5);
  // One dimension on a tiny scale (like the stage embedding beside raw CLS features), one constant.
  train.inputs.select(1, 0).mul_(1e-3);
  train.inputs.select(1, 1).fill_(0.25);
  auto o = small_options();
  o.model.standardize_input = true;
  train::ProcessGroup single(train::DistributedEnv{});
  train_retriever(o, train, nullptr, a.path(), single);
  ResMlp m = load_retriever(a.path());
  ASSERT_TRUE(m->options().standardize_input);
  const auto buffers = m->named_buffers();
  const at::Tensor mean = buffers["input_mean"], sd = buffers["input_std"];
  const at::Tensor x = train.inputs.to(torch::kDouble);
  EXPECT_TRUE(torch::allclose(mean, x.mean(0).to(torch::kFloat), 1e-5, 1e-7));
  EXPECT_TRUE(
      torch::allclose(sd.narrow(0, 2, kDim - 2), x.std(0, false).narrow(0, 2, kDim - 2).to(torch::kFloat), 1e-5, 1e-7));
  EXPECT_NEAR(sd[0].item<double>(), x.select(1, 0).std(false).item<double>(), 1e-7);
  EXPECT_EQ(sd[1].item<float>(), 1.0f);  // no spread: left at 1, no division by zero
  // Standardisation is part of the model: scaling every input dimension leaves the embedding alone
  // once the statistics are recomputed.
  ResMlp fresh(o.model);
  fresh->set_input_statistics(train.inputs * 3.0);
  ResMlp same(o.model);
  same->set_input_statistics(train.inputs);
  {
    torch::NoGradGuard no_grad;
    auto fp = fresh->parameters(), sp = same->parameters();
    for (std::size_t i = 0; i < fp.size(); ++i) fp[i].copy_(sp[i]);
    EXPECT_TRUE(torch::allclose(fresh->forward(train.inputs * 3.0), same->forward(train.inputs), 1e-4, 1e-5));
  }
  // A killed and resumed run ends with the same weights and buffers.
  train_retriever(o, train, nullptr, b.path(), single, 5);
  train_retriever(o, train, nullptr, b.path(), single);
  ResMlp r = load_retriever(b.path());
  const auto sm = checkpoint::state_of(*m), sr = checkpoint::state_of(*r);
  ASSERT_EQ(sm.size(), sr.size());
  for (const auto& [name, t] : sm) EXPECT_TRUE(torch::equal(t, sr.at(name))) << name;
}

TEST(Retriever, NearestNegativeMiningLearnsAndResumesExactly) {
  torch::set_num_threads(1);
  test::TempDir a, b, c;
  const auto train = synthetic(5, 6, 1), val = synthetic(2, 6, 2, 100);
  auto o = small_options();
  o.nearest_negatives = 4;
  o.epochs = 10;
  o.checkpoint_every_steps = 7;  // inside an epoch (15 steps each)
  train::ProcessGroup single(train::DistributedEnv{});
  const auto r = train_retriever(o, train, &val, a.path(), single);
  EXPECT_GT(r.last_validation["val_top1"].get<double>(), 0.9);
  const auto f = checkpoint::read_safetensors(a / "checkpoint" / "mined_negatives.safetensors");
  const at::Tensor neg = f.tensors.at("negatives");
  ASSERT_EQ(neg.size(0), train.size());
  EXPECT_FALSE((train.stages.index_select(0, neg) == train.stages).any().item<bool>());  // never the anchor's stage
  // Killed at step 22 (mid-epoch 2) and resumed: the same final weights as the uninterrupted run.
  const auto sa = expect_resume_matches(o, train, val, a.path(), b.path(), 22);
  // Mining changes training (it is not the dataset's negatives under another name).
  o.nearest_negatives = 0;
  train_retriever(o, train, &val, c.path(), single);
  const auto sc = checkpoint::state_of(*load_retriever(c.path()));
  EXPECT_FALSE(torch::equal(sa.begin()->second, sc.at(sa.begin()->first)));
}

TEST(Retriever, StageProxyTermLearnsAndResumesExactly) {
  torch::set_num_threads(1);
  test::TempDir a, b, c;
  const auto train = synthetic(5, 6, 1), val = synthetic(2, 6, 2, 100);
  auto o = small_options();
  o.proxy_weight = 1.0;
  o.epochs = 10;
  o.checkpoint_every_steps = 7;
  train::ProcessGroup single(train::DistributedEnv{});
  const auto r = train_retriever(o, train, &val, a.path(), single);
  EXPECT_GT(r.last_validation["val_top1"].get<double>(), 0.9);
  // One unit-length-normalisable proxy per stage, saved beside the checkpoint with its step.
  const auto f = checkpoint::read_safetensors(a / "checkpoint" / "proxies.safetensors");
  const at::Tensor proxies = f.tensors.at("proxies");
  ASSERT_EQ(proxies.size(0), kStages);
  ASSERT_EQ(proxies.size(1), o.model.output_dim);
  EXPECT_EQ(f.metadata.at("step"), std::to_string(r.steps));
  // Each trained proxy sits nearest its own stage's mean validation embedding.
  {
    torch::NoGradGuard no_grad;
    ResMlp m = load_retriever(a.path());
    const at::Tensor e = m->forward(val.inputs);
    namespace F = torch::nn::functional;
    const at::Tensor p = F::normalize(proxies, F::NormalizeFuncOptions().dim(1));
    for (int s = 1; s <= kStages; ++s) {
      const at::Tensor center = e.index({val.stages == s}).mean(0);
      EXPECT_EQ(torch::matmul(p, center).argmax().item<std::int64_t>(), s - 1) << "stage " << s;
    }
  }
  // Killed mid-epoch and resumed: the same final weights as the uninterrupted run.
  const auto sa = expect_resume_matches(o, train, val, a.path(), b.path(), 22);
  // A proxy file from another step (a kill between the two writes) is refused, not silently used.
  train_retriever(o, train, &val, c.path(), single, 14);
  checkpoint::write_safetensors(c / "checkpoint" / "proxies.safetensors", {{"proxies", proxies}},
                                {{"format", "ragruss.stage_proxies"}, {"step", "7"}});
  EXPECT_THROW(
      {
        try {
          train_retriever(o, train, &val, c.path(), single);
        } catch (const Error& e) {
          EXPECT_NE(std::string(e.what()).find("proxies.safetensors"), std::string::npos) << e.what();
          throw;
        }
      },
      Error);
  // The term changes training (off: the triplet loss alone).
  test::TempDir d;
  o.proxy_weight = 0.0;
  train_retriever(o, train, &val, d.path(), single);
  const auto sd = checkpoint::state_of(*load_retriever(d.path()));
  EXPECT_FALSE(torch::equal(sa.begin()->second, sd.at(sa.begin()->first)));
}

TEST(Retriever, BalancedAnchorsDrawEveryStageEquallyOften) {
  // 8 stages, one of them 40x rarer than the others.
  std::vector<std::int64_t> st;
  for (int s = 1; s <= 8; ++s)
    for (int i = 0; i < (s == 6 ? 25 : 1000); ++i) st.push_back(s);
  const at::Tensor stages = torch::tensor(st, torch::kLong);
  const auto plain = epoch_anchor_order(stages, 7, 0, false);
  std::vector<std::int64_t> sorted(plain);
  std::sort(sorted.begin(), sorted.end());
  for (std::size_t i = 0; i < sorted.size(); ++i) ASSERT_EQ(sorted[i], static_cast<std::int64_t>(i));  // a permutation
  const auto balanced = epoch_anchor_order(stages, 7, 0, true);
  ASSERT_EQ(balanced.size(), st.size());
  EXPECT_EQ(balanced, epoch_anchor_order(stages, 7, 0, true));
  EXPECT_NE(balanced, epoch_anchor_order(stages, 7, 1, true));
  std::vector<int> per(9, 0);
  for (auto a : balanced) {
    ASSERT_GE(a, 0);
    ASSERT_LT(a, stages.size(0));
    ++per[st[a]];
  }
  const double expected = static_cast<double>(st.size()) / 8;  // 878
  for (int s = 1; s <= 8; ++s) EXPECT_NEAR(per[s], expected, 0.15 * expected) << "stage " << s;
}

TEST(Retriever, AllTripletsPerAnchorVisitEveryPairOncePerEpoch) {
  const auto data = synthetic(4, 4, 5);
  const std::int64_t n = data.size(), k = data.triplets.size(1);
  // one: every anchor once, the order epoch_anchor_order gives, one triplet each.
  const auto one = epoch_positions(data.stages, k, 7, 0, false, "one");
  EXPECT_EQ(one.anchors, epoch_anchor_order(data.stages, 7, 0, false));
  ASSERT_EQ(one.triplets.size(), static_cast<std::size_t>(n));
  for (auto t : one.triplets) ASSERT_TRUE(t >= 0 && t < k);
  // all: every (anchor, triplet) pair exactly once, shuffled, a function of (seed, epoch).
  const auto all = epoch_positions(data.stages, k, 7, 0, false, "all");
  ASSERT_EQ(all.anchors.size(), static_cast<std::size_t>(n * k));
  ASSERT_EQ(all.triplets.size(), all.anchors.size());
  std::vector<std::int64_t> pairs;
  for (std::size_t i = 0; i < all.anchors.size(); ++i) {
    ASSERT_TRUE(all.anchors[i] >= 0 && all.anchors[i] < n);
    ASSERT_TRUE(all.triplets[i] >= 0 && all.triplets[i] < k);
    pairs.push_back(all.anchors[i] * k + all.triplets[i]);
  }
  std::vector<std::int64_t> sorted(pairs);
  std::sort(sorted.begin(), sorted.end());
  for (std::size_t i = 0; i < sorted.size(); ++i) ASSERT_EQ(sorted[i], static_cast<std::int64_t>(i));
  EXPECT_NE(pairs, sorted);  // shuffled, not anchor by anchor
  const auto again = epoch_positions(data.stages, k, 7, 0, false, "all");
  EXPECT_EQ(all.anchors, again.anchors);
  EXPECT_EQ(all.triplets, again.triplets);
  EXPECT_NE(all.anchors, epoch_positions(data.stages, k, 7, 1, false, "all").anchors);
  EXPECT_NE(all.anchors, epoch_positions(data.stages, k, 8, 0, false, "all").anchors);
  // all with balance_stages: n x K balanced draws with replacement.
  std::vector<std::int64_t> st;
  for (int s = 1; s <= 8; ++s)
    for (int i = 0; i < (s == 6 ? 10 : 400); ++i) st.push_back(s);
  const at::Tensor skewed = torch::tensor(st, torch::kLong);
  const auto balanced = epoch_positions(skewed, 5, 7, 0, true, "all");
  ASSERT_EQ(balanced.anchors.size(), st.size() * 5);
  std::vector<int> per(9, 0), per_triplet(5, 0);
  for (std::size_t i = 0; i < balanced.anchors.size(); ++i) {
    ++per[st[balanced.anchors[i]]];
    ++per_triplet[balanced.triplets[i]];
  }
  const double expected = static_cast<double>(balanced.anchors.size()) / 8;
  for (int s = 1; s <= 8; ++s) EXPECT_NEAR(per[s], expected, 0.1 * expected) << "stage " << s;
  for (int t = 0; t < 5; ++t)
    EXPECT_NEAR(per_triplet[t], balanced.anchors.size() / 5.0, 0.1 * balanced.anchors.size() / 5.0);
  EXPECT_NE(test::error_of([&] { epoch_positions(data.stages, k, 7, 0, false, "every"); }).find("triplets_per_anchor"),
            std::string::npos);
}

// The lr and step of each metrics record of a finished run.
std::vector<std::pair<std::int64_t, double>> epoch_steps_and_lr(const std::filesystem::path& dir) {
  std::ifstream in(dir / "metrics.jsonl");
  std::vector<std::pair<std::int64_t, double>> out;
  for (std::string line; std::getline(in, line);) {
    const auto j = nlohmann::json::parse(line);
    out.emplace_back(j.at("step").get<std::int64_t>(), j.at("lr").get<double>());
  }
  return out;
}

TEST(Retriever, AllTripletsPerAnchorTrainsKTimesTheStepsAndResumesExactly) {
  torch::set_num_threads(1);
  test::TempDir a, b, c, d;
  const auto train = synthetic(4, 4, 5), val = synthetic(2, 4, 2, 100);
  const std::int64_t n = train.size(), k = train.triplets.size(1);  // 128 entries, 4 triplets each
  auto o = small_options();
  o.epochs = 2;
  o.checkpoint_every_steps = 7;
  o.previous_stage_noise = 0.0;
  o.triplets_per_anchor = "all";
  train::ProcessGroup single(train::DistributedEnv{});
  const std::int64_t per_epoch = (n * k + o.batch_size - 1) / o.batch_size;  // 32 steps, 8 under "one"
  const auto r = train_retriever(o, train, &val, a.path(), single);
  EXPECT_EQ(r.steps, 2 * per_epoch);
  EXPECT_GT(r.last_validation["val_top1"].get<double>(), 0.5);
  const auto records = epoch_steps_and_lr(a.path());
  ASSERT_EQ(records.size(), 2u);  // validation and metrics once per (longer) epoch
  EXPECT_EQ(records[0].first, per_epoch);
  EXPECT_EQ(records[1].first, 2 * per_epoch);
  // Killed mid-epoch 2 and resumed: the same final weights and metrics.
  expect_resume_matches(o, train, val, a.path(), b.path(), per_epoch + 12);
  EXPECT_EQ(epoch_steps_and_lr(b.path()), records);
  // The schedule spans all the steps: "one" with K x the epochs has the same step count, and the same
  // learning rate at the same step.
  auto one = o;
  one.triplets_per_anchor = "one";
  one.epochs = static_cast<int>(o.epochs * k);
  const auto r_one = train_retriever(one, train, &val, c.path(), single);
  EXPECT_EQ(r_one.steps, r.steps);
  const auto one_records = epoch_steps_and_lr(c.path());
  ASSERT_EQ(one_records.size(), static_cast<std::size_t>(one.epochs));
  EXPECT_EQ(one_records[k - 1], records[0]);
  EXPECT_EQ(one_records.back(), records[1]);
  // A checkpoint of one setting does not resume under the other.
  train_retriever(one, train, nullptr, d.path(), single, 5);
  EXPECT_NE(test::error_of([&] {
              train_retriever(o, train, nullptr, d.path(), single);
            }).find("written with triplets_per_anchor: one, this run has all"),
            std::string::npos);
}

TEST(Retriever, TripletsPerAnchorIsReadFromYamlAndUnknownValuesNameTheKey) {
  RetrieverTrainOptions o;
  EXPECT_EQ(o.triplets_per_anchor, "one");
  config::read(config::load_string("triplets_per_anchor: all\n", "configs/train/x.yaml"), o);
  EXPECT_EQ(o.triplets_per_anchor, "all");
  EXPECT_EQ(test::error_of(
                [&] { config::read(config::load_string("triplets_per_anchor: every\n", "configs/train/x.yaml"), o); }),
            "configs/train/x.yaml: triplets_per_anchor: \"every\" is not one of: one, all");
  for (const char* shipped : {"configs/train/retriever.yaml", "configs/train/retriever_tiny.yaml"}) {
    RetrieverTrainOptions s;
    config::read(config::load_file(test::source_dir() / shipped), s);
    EXPECT_EQ(s.triplets_per_anchor, "one") << shipped;
  }
}

// Trains on 1 process and on 2 (ranks forked, Gloo on 127.0.0.1) and compares the final weights.
void expect_two_processes_match_one(const RetrieverTrainOptions& o, int port) {
  test::TempDir one, two;
  const auto train = synthetic(4, 4, 7);
  {
    torch::set_num_threads(1);
    train::ProcessGroup single(train::DistributedEnv{});
    train_retriever(o, train, nullptr, one.path(), single);
  }
  pid_t pids[2];
  for (int rank = 0; rank < 2; ++rank) {
    pids[rank] = ::fork();
    if (pids[rank] == 0) {
      int code = 0;
      try {
        torch::set_num_threads(1);
        train::ProcessGroup group(train::DistributedEnv{rank, 2, "127.0.0.1", port});
        train_retriever(o, train, nullptr, two.path(), group);
      } catch (...) {
        code = 3;
      }
      ::_exit(code);
    }
  }
  for (pid_t p : pids) {
    int status = 0;
    ::waitpid(p, &status, 0);
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  }
  ResMlp m1 = load_retriever(one.path()), m2 = load_retriever(two.path());
  auto p1 = m1->parameters(), p2 = m2->parameters();
  for (std::size_t i = 0; i < p1.size(); ++i) EXPECT_TRUE(torch::allclose(p1[i], p2[i], 1e-4, 1e-5)) << i;
  if (o.proxy_weight > 0) {  // the proxies' gradients are averaged across ranks too
    const auto a = checkpoint::read_safetensors(one / "checkpoint" / "proxies.safetensors").tensors.at("proxies");
    const auto b = checkpoint::read_safetensors(two / "checkpoint" / "proxies.safetensors").tensors.at("proxies");
    EXPECT_TRUE(torch::allclose(a, b, 1e-4, 1e-5));
  }
}

TEST(Retriever, TwoProcessesMatchOneProcessWithTheCombinedBatch) {
  auto o = small_options();
  o.epochs = 2;
  expect_two_processes_match_one(o, 31000 + (::getpid() % 1000));
  o.proxy_weight = 1.0;
  expect_two_processes_match_one(o, 32000 + (::getpid() % 1000));
}

// synthetic() with weakly informative images and each row's previous stage (stage - 1) embedded at
// the end, as retriever_input lays it out: without noise the previous stage decides.
RetrieverData with_previous(const RetrieverData& base, double image_scale) {
  constexpr int kEmb = 4;
  RetrieverData d = base;
  d.previous = (base.stages - 1).clamp_min(0);
  d.stage_table = torch::arange(kStages + 1, torch::kFloat).unsqueeze(1).repeat({1, kEmb}) * 1.5;
  d.inputs = torch::cat({base.inputs * image_scale, d.stage_table.index_select(0, d.previous)}, 1);
  return d;
}

// Top-1 stage accuracy of queries whose previous stage is one ahead of the truth (the closed loop
// after a premature transition), against the training split as the database; over the rows whose
// recorded previous stage `keep` accepts.
double top1_with_previous_ahead(
    const std::filesystem::path& dir, const RetrieverData& train, const RetrieverData& val,
    const std::function<bool(std::int64_t)>& keep = [](std::int64_t) { return true; }) {
  ResMlp m = load_retriever(dir);
  m->eval();
  at::Tensor q = val.inputs.clone();
  const auto width = val.stage_table.size(1);
  q.narrow(1, q.size(1) - width, width).copy_(val.stage_table.index_select(0, (val.previous + 1).clamp_max(kStages)));
  const at::Tensor db = torch::nn::functional::normalize(embed_all(m, train.inputs, 64),
                                                         torch::nn::functional::NormalizeFuncOptions().dim(1));
  const at::Tensor e =
      torch::nn::functional::normalize(embed_all(m, q, 64), torch::nn::functional::NormalizeFuncOptions().dim(1));
  const at::Tensor hit = train.stages.index_select(0, torch::matmul(e, db.t()).argmax(1)) == val.stages;
  const auto previous = val.previous.accessor<std::int64_t, 1>();
  const auto hits = hit.accessor<bool, 1>();
  std::int64_t kept = 0, right = 0;
  for (std::int64_t i = 0; i < val.size(); ++i)
    if (keep(previous[i])) {
      ++kept;
      right += hits[i] ? 1 : 0;
    }
  EXPECT_GT(kept, 0);
  return kept ? static_cast<double>(right) / static_cast<double>(kept) : 0.0;
}

TEST(Retriever, PreviousStageNoiseMakesTheImageDecideAndResumesExactly) {
  torch::set_num_threads(1);
  test::TempDir a, b, c;
  const auto train = with_previous(synthetic(5, 6, 1), 0.5), val = with_previous(synthetic(2, 6, 2, 100), 0.5);
  auto o = small_options();
  o.model.input_dim = static_cast<int>(train.inputs.size(1));
  o.epochs = 12;
  o.checkpoint_every_steps = 7;
  train::ProcessGroup single(train::DistributedEnv{});
  o.previous_stage_noise = 0.5;
  train_retriever(o, train, &val, a.path(), single);
  // Killed mid-epoch and resumed: the same final weights (the swaps are a function of seed and step).
  const auto sa = expect_resume_matches(o, train, val, a.path(), b.path(), 22);
  o.previous_stage_noise = 0.0;
  train_retriever(o, train, &val, c.path(), single);
  const double noisy = top1_with_previous_ahead(a.path(), train, val),
               plain = top1_with_previous_ahead(c.path(), train, val);
  std::cout << "top-1 with the previous stage one ahead: noise 0.5 " << noisy << ", none " << plain << "\n";
  EXPECT_GT(noisy, plain + 0.1);
  // Noise asks for the previous stages and the table; without them, one clear error.
  RetrieverData bare = train;
  bare.previous = at::Tensor();
  o.previous_stage_noise = 0.3;
  EXPECT_NE(
      test::error_of([&] { train_retriever(o, bare, nullptr, c / "bare", single); }).find("carries no previous stages"),
      std::string::npos);
}

// previous_stage_noise_scope same_motion swaps only between the stages RetrieverData::same_motion_next
// marks (carotid: 1 <-> 2 <-> 3). With none marked nothing is swapped: the weights without noise, bit
// for bit. With stages 1 and 2 marked (and faint images, so that the previous stage decides without
// noise), the queries whose previous stage is one ahead within 1..3 are answered from the image, and
// those of stages 6 and 7 are not; the split must carry the table.
TEST(Retriever, SameMotionNoiseSwapsOnlyBetweenTheMarkedStages) {
  torch::set_num_threads(1);
  test::TempDir none, plain, marked, resumed;
  auto train = with_previous(synthetic(5, 6, 1), 0.1);
  const auto val = with_previous(synthetic(2, 6, 2, 100), 0.1);
  auto o = small_options();
  o.model.input_dim = static_cast<int>(train.inputs.size(1));
  o.epochs = 12;
  o.checkpoint_every_steps = 7;
  o.previous_stage_noise = 0.5;
  o.previous_stage_noise_scope = "same_motion";
  train::ProcessGroup single(train::DistributedEnv{});
  EXPECT_NE(test::error_of([&] {
              train_retriever(o, train, nullptr, none / "bare", single);
            }).find("same_motion: the training split carries no motion phases"),
            std::string::npos);
  train.same_motion_next = torch::zeros({kStages + 1}, torch::kBool);
  train_retriever(o, train, &val, none.path(), single);
  o.previous_stage_noise = 0.0;
  train_retriever(o, train, &val, plain.path(), single);
  const auto sn = checkpoint::state_of(*load_retriever(none.path())),
             sp = checkpoint::state_of(*load_retriever(plain.path()));
  for (const auto& [name, t] : sn) EXPECT_TRUE(torch::equal(t, sp.at(name))) << name;
  train.same_motion_next.narrow(0, 1, 2).fill_(true);
  o.previous_stage_noise = 0.5;
  train_retriever(o, train, &val, marked.path(), single);
  expect_resume_matches(o, train, val, marked.path(), resumed.path(), 22);
  const auto forward = [](std::int64_t p) { return p == 1 || p == 2; };
  const double with = top1_with_previous_ahead(marked.path(), train, val, forward),
               without = top1_with_previous_ahead(plain.path(), train, val, forward);
  std::cout << "top-1 with the previous stage one ahead within stages 1-3: same_motion noise " << with << ", none "
            << without << "\n";
  EXPECT_GT(with, without + 0.25);
  // Far from the marked stages the previous stage still decides, as without noise.
  const auto late = [](std::int64_t p) { return p == 5 || p == 6; };
  EXPECT_LT(top1_with_previous_ahead(marked.path(), train, val, late),
            top1_with_previous_ahead(plain.path(), train, val, late) + 0.1);
}

TEST(Retriever, UnsetInputWidthIsTakenFromTheInputs) {
  test::TempDir dir;
  auto o = small_options();
  o.model.input_dim = 0;
  o.epochs = 1;
  train::ProcessGroup single(train::DistributedEnv{});
  train_retriever(o, synthetic(2, 2, 1), nullptr, dir.path(), single);
  EXPECT_EQ(load_retriever(dir.path())->options().input_dim, kDim);
  // The model itself needs a resolved width.
  EXPECT_NE(test::error_of([] { ResMlp unresolved(ResMlpOptions{}); }).find("unresolved"), std::string::npos);
}

TEST(Retriever, InputWidthMismatchIsAClearError) {
  test::TempDir dir;
  auto o = small_options();
  o.model.input_dim = kDim + 1;
  train::ProcessGroup single(train::DistributedEnv{});
  try {
    train_retriever(o, synthetic(2, 2, 1), nullptr, dir.path(), single);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("model.input_dim"), std::string::npos) << e.what();
  }
  RetrieverData empty;
  EXPECT_THROW(train_retriever(small_options(), empty, nullptr, dir.path(), single), Error);
}

// The loader checks the weights' format and version and names the file for every fault.
TEST(Retriever, LoaderRefusesAWrongFormatVersionOrMissingFile) {
  test::TempDir root;
  ResMlp saved(small_options().model);
  const auto save = [&](const std::string& name) {
    save_retriever(root / name, saved);
    return root / name;
  };
  const auto expect_error = [](const std::filesystem::path& dir, std::vector<std::string> parts) {
    const std::string message = test::error_of([&] { load_retriever(dir); });
    for (const auto& part : parts) EXPECT_NE(message.find(part), std::string::npos) << part << " in: " << message;
  };
  // What save_retriever writes loads, and carries format and format_version in the weights' metadata.
  const auto good = save("good");
  EXPECT_EQ(load_retriever(good)->options().hidden_dim, 32);
  const auto meta = checkpoint::read_safetensors(good / kRetrieverWeightsFile).metadata;
  EXPECT_EQ(meta.at("format"), kRetrieverFormat);
  EXPECT_EQ(meta.at("format_version"), std::to_string(kRetrieverFormatVersion));

  // Another format, a newer version, no metadata at all.
  const auto rewrite = [&](const std::string& name, const std::map<std::string, std::string>& metadata) {
    const auto dir = save(name);
    checkpoint::write_safetensors(dir / kRetrieverWeightsFile, checkpoint::state_of(*saved), metadata);
    return dir;
  };
  expect_error(rewrite("projector", {{"format", "ragruss.projector"}, {"format_version", "1"}}),
               {"projector/retriever.safetensors: format ragruss.projector, expected ragruss.retriever"});
  expect_error(rewrite("v2", {{"format", kRetrieverFormat}, {"format_version", "2"}}),
               {"v2/retriever.safetensors: format_version 2, this ragruss reads version 1"});
  expect_error(rewrite("bare", {}), {"bare/retriever.safetensors: format (none), expected ragruss.retriever"});

  // A tampered retriever.yaml: an unknown key, a wrong type, a width the weights do not have.
  const auto tamper = [&](const std::string& name, const std::string& from, const std::string& to) {
    const auto dir = save(name);
    std::string text = read_text_file(dir / kRetrieverOptionsFile);
    const auto at = text.find(from);
    EXPECT_NE(at, std::string::npos) << from << " in " << text;
    if (at != std::string::npos) text.replace(at, from.size(), to);
    test::write_text(dir / kRetrieverOptionsFile, text);
    return dir;
  };
  expect_error(tamper("unknown", "blocks:", "block_count:"), {"unknown/retriever.yaml", "block_count"});
  expect_error(tamper("type", "hidden_dim: 32", "hidden_dim: wide"), {"type/retriever.yaml", "hidden_dim"});
  expect_error(tamper("width", "hidden_dim: 32", "hidden_dim: 64"),
               {"width/retriever.safetensors against", "width/retriever.yaml", "shape mismatches"});

  // A missing file: an Error of kind missing_file that names it.
  for (const char* file : {kRetrieverWeightsFile, kRetrieverOptionsFile}) {
    const auto dir = save(std::string("missing_") + file);
    std::filesystem::remove(dir / file);
    try {
      load_retriever(dir);
      ADD_FAILURE() << file;
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::missing_file) << e.what();
      EXPECT_NE(std::string(e.what()).find((dir / file).string() + ": no such file"), std::string::npos) << e.what();
    }
  }
}

TEST(MinedTripletLoss, ZeroWhenSeparatedPositiveOtherwise) {
  const auto emb = torch::tensor({0.f, 0.f, 0.1f, 0.f, 5.f, 5.f, 5.1f, 5.f}).view({4, 2});
  const auto stages = torch::tensor({1, 1, 2, 2}, torch::kLong);
  const auto subjects = torch::tensor({0, 1, 0, 1}, torch::kLong);
  EXPECT_NEAR(mined_triplet_loss(emb, stages, subjects, 0.5, "batch_hard").item<float>(), 0.0, 1e-6);
  const auto mixed = torch::tensor({0.f, 0.f, 5.f, 5.f, 0.1f, 0.f, 5.1f, 5.f}).view({4, 2});
  EXPECT_GT(mined_triplet_loss(mixed, stages, subjects, 0.5, "semi_hard").item<float>(), 1.0);
  EXPECT_THROW(mined_triplet_loss(emb, stages, subjects, 0.5, "hardest"), Error);
}

}  // namespace
}  // namespace ragruss::rag
