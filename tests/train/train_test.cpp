#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <torch/torch.h>

#include <csignal>
#include <fstream>

#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/train/distributed.h"
#include "ragruss/train/schedule.h"
#include "ragruss/train/state.h"
#include "support/test_support.h"

namespace ragruss::train {
namespace {

TEST(CosineSchedule, WarmsUpThenDecays) {
  CosineSchedule s{1e-3, 0.0, 0.1, 100};
  EXPECT_NEAR(s.lr(0), 1e-4, 1e-12);
  EXPECT_NEAR(s.lr(9), 1e-3, 1e-12);
  EXPECT_NEAR(s.lr(10), 1e-3, 1e-12);
  EXPECT_NEAR(s.lr(55), 0.5e-3, 1e-5);
  EXPECT_LT(s.lr(99), 1e-5);
  for (int i = 11; i < 100; ++i) EXPECT_LE(s.lr(i), s.lr(i - 1));
}

// A tiny regression model trained for `steps` steps, optionally checkpointing and resuming at `stop`.
torch::Tensor train_linear(const std::filesystem::path& dir, int steps, int stop) {
  torch::manual_seed(0);
  torch::nn::Linear model(4, 2);
  torch::optim::AdamW opt(model->parameters(), torch::optim::AdamWOptions(1e-2).weight_decay(1e-2));
  int start = 0;
  if (auto p = load_state(dir, *model, opt)) start = static_cast<int>(p->step);
  for (int step = start; step < steps; ++step) {
    torch::manual_seed(100 + step);
    auto x = torch::randn({8, 4});
    auto loss = (model->forward(x) - x.narrow(1, 0, 2)).pow(2).mean();
    opt.zero_grad();
    loss.backward();
    opt.step();
    if (step + 1 == stop) {
      save_state(dir, *model, opt, {step + 1, 0, {}});
      return {};
    }
  }
  return model->weight.detach().clone();
}

TEST(TrainState, ResumeReproducesUninterruptedRun) {
  test::TempDir a, b;
  const auto straight = train_linear(a.path(), 20, -1);
  EXPECT_FALSE(train_linear(b.path(), 20, 7).defined());
  const auto resumed = train_linear(b.path(), 20, -1);
  EXPECT_TRUE(torch::equal(straight, resumed));
}

TEST(TrainState, EqualStatesSaveEqualModelBytes) {
  // The model archive does not name the temporary it was written through (whose name holds the
  // pid and a counter), so a resumed run's checkpoint can be compared with an uninterrupted one's.
  test::TempDir a, b;
  torch::manual_seed(0);
  torch::nn::Linear model(4, 2);
  torch::optim::AdamW opt(model->parameters());
  save_state(a.path(), *model, opt, {1, 0, {}});
  save_state(b.path(), *model, opt, {1, 0, {}});
  EXPECT_EQ(read_text_file(a / "model.pt"), read_text_file(b / "model.pt"));
  EXPECT_EQ(read_text_file(a / "model.pt").find(".model.tmp"), std::string::npos);
}

// A full disk while a checkpoint is written (here a file size limit, so write() fails with EFBIG):
// an Error of kind environment naming the file, no temporary and no state.json left, and a save once
// the space is back succeeds. libtorch's zip writer, finishing into a failed file stream, used to
// throw from its destructor here and abort the process.
TEST(TrainState, FullDiskIsAnEnvironmentErrorAndLeavesNoCheckpoint) {
  test::TempDir dir;
  torch::manual_seed(0);
  torch::nn::Linear model(256, 256);  // 257 KB of weights, 514 KB of optimizer moments
  torch::optim::AdamW opt(model->parameters());
  rlimit old{};
  ASSERT_EQ(::getrlimit(RLIMIT_FSIZE, &old), 0);
  if (old.rlim_max != RLIM_INFINITY && old.rlim_max < 64 * 1024) GTEST_SKIP() << "file size limit below 64 KiB already";
  const auto previous_handler = std::signal(SIGXFSZ, SIG_IGN);
  rlimit small = old;
  small.rlim_cur = 64 * 1024;
  ASSERT_EQ(::setrlimit(RLIMIT_FSIZE, &small), 0);
  ErrorKind kind = ErrorKind::bad_input;
  std::string message;
  try {
    save_state(dir.path(), *model, opt, {1, 0, {}});
  } catch (const Error& e) {
    kind = e.kind();
    message = e.what();
  }
  ::setrlimit(RLIMIT_FSIZE, &old);
  std::signal(SIGXFSZ, previous_handler);
  EXPECT_EQ(kind, ErrorKind::environment) << message;
  EXPECT_NE(message.find("model.pt"), std::string::npos) << message;
  EXPECT_NE(message.find("File too large"), std::string::npos) << message;
  for (const auto& e : std::filesystem::directory_iterator(dir.path()))
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << "temporary left: " << e.path();
  EXPECT_FALSE(std::filesystem::exists(dir / "state.json"));
  EXPECT_FALSE(load_state(dir.path(), *model, opt).has_value());
  save_state(dir.path(), *model, opt, {1, 0, {}});
  EXPECT_EQ(load_state(dir.path(), *model, opt)->step, 1);
}

TEST(TrainState, MismatchedModelIsAClearError) {
  test::TempDir dir;
  torch::nn::Linear small(2, 2), big(3, 3);
  torch::optim::AdamW o1(small->parameters()), o2(big->parameters());
  save_state(dir.path(), *small, o1, {1, 0, {}});
  EXPECT_THROW(load_state(dir.path(), *big, o2), Error);
}

TEST(MetricsLog, TruncatesRecordsAfterResumePoint) {
  test::TempDir dir;
  MetricsLog log(dir / "m.jsonl");
  for (int s = 1; s <= 5; ++s) log.write({{"step", s}});
  log.truncate_after(3);
  std::ifstream in(dir / "m.jsonl");
  int lines = 0;
  for (std::string l; std::getline(in, l);) ++lines;
  EXPECT_EQ(lines, 3);
}

std::vector<std::string> lines_of(const std::filesystem::path& file) {
  std::ifstream in(file);
  std::vector<std::string> out;
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

TEST(MetricsLog, FreshStartDropsEveryRecordAndATornLineGoes) {
  test::TempDir dir;
  MetricsLog log(dir / "m.jsonl");
  log.write({{"step", 0}, {"val_loss", 1.0}});
  log.write({{"step", 1}});
  std::ofstream(dir / "m.jsonl", std::ios::app) << "{\"step\": 2, \"train_lo";  // killed mid-record
  log.truncate_after(1);
  EXPECT_EQ(lines_of(dir / "m.jsonl"), (std::vector<std::string>{R"({"step":0,"val_loss":1.0})", R"({"step":1})"}));
  log.truncate_after(-1);  // a run that starts over (no checkpoint) repeats none of them
  EXPECT_TRUE(lines_of(dir / "m.jsonl").empty());
}

TEST(Distributed, EnvironmentParsing) {
  ::setenv("WORLD_SIZE", "3", 1);
  ::setenv("RANK", "2", 1);
  auto env = DistributedEnv::from_environment();
  EXPECT_EQ(env.world_size, 3);
  EXPECT_EQ(env.rank, 2);
  ::setenv("RANK", "5", 1);
  EXPECT_THROW(DistributedEnv::from_environment(), Error);
  ::setenv("RANK", "x", 1);
  EXPECT_THROW(DistributedEnv::from_environment(), Error);
  ::unsetenv("WORLD_SIZE");
  ::unsetenv("RANK");
  EXPECT_FALSE(DistributedEnv::from_environment().enabled());
}

TEST(Distributed, TwoProcessesAllreduceOnLoopback) {
  // Fork before touching torch threads in the children; each child reduces its rank.
  const int port = 29000 + (::getpid() % 2000);
  pid_t pids[2];
  for (int rank = 0; rank < 2; ++rank) {
    pids[rank] = ::fork();
    if (pids[rank] == 0) {
      int code = 1;
      try {
        DistributedEnv env{rank, 2, "127.0.0.1", port};
        ProcessGroup group(env);
        std::vector<at::Tensor> t{torch::full({3}, static_cast<float>(rank + 1))};
        group.allreduce_mean(t);
        code = torch::allclose(t[0], torch::full({3}, 1.5f)) ? 0 : 2;
      } catch (...) {
        code = 3;
      }
      ::_exit(code);
    }
  }
  for (pid_t p : pids) {
    int status = 0;
    ::waitpid(p, &status, 0);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "child exit " << WEXITSTATUS(status);
  }
}

}  // namespace
}  // namespace ragruss::train
