// The data-parallel backend option: auto | gloo | nccl. NCCL exists only in builds whose libtorch has
// CUDA; asking for it elsewhere is a clear one-line error, before any process group starts.
#include <gtest/gtest.h>

#include <string>

#include "ragruss/core/error.h"
#include "ragruss/train/distributed.h"
#include "support/test_support.h"

namespace ragruss::train {
namespace {

using test::error_of;

TEST(DistributedBackend, ParsesTheThreeNamesAndRejectsOthers) {
  EXPECT_EQ(parse_backend("auto"), Backend::kAuto);
  EXPECT_EQ(parse_backend("gloo"), Backend::kGloo);
  EXPECT_EQ(parse_backend("nccl"), Backend::kNccl);
  const auto msg = error_of([] { parse_backend("mpi", "train.backend"); });
  EXPECT_NE(msg.find("train.backend"), std::string::npos) << msg;
  EXPECT_NE(msg.find("\"mpi\""), std::string::npos) << msg;
  EXPECT_STREQ(backend_name(Backend::kNccl), "nccl");
}

TEST(DistributedBackend, AutoPicksNcclOnlyForCudaTensorsOnABuildWithIt) {
  EXPECT_EQ(resolve_backend(Backend::kAuto, false), Backend::kGloo);
  EXPECT_EQ(resolve_backend(Backend::kAuto, true), nccl_available() ? Backend::kNccl : Backend::kGloo);
  EXPECT_EQ(resolve_backend(Backend::kGloo, true), Backend::kGloo);
  const auto cpu = error_of([] { resolve_backend(Backend::kNccl, false); });
  EXPECT_NE(cpu.find("nccl"), std::string::npos) << cpu;
  ProcessGroup single(DistributedEnv{}, ProcessGroupOptions{Backend::kAuto, false, -1});
  EXPECT_EQ(single.backend(), Backend::kGloo);
}

TEST(DistributedBackend, NcclOnABuildWithoutItIsAClearOneLineError) {
  if (nccl_available()) GTEST_SKIP() << "this build has NCCL";
  const auto msg = error_of([] { ProcessGroup g(DistributedEnv{}, ProcessGroupOptions{Backend::kNccl, true, 0}); });
  EXPECT_EQ(msg, "backend: nccl was requested but this build has no NCCL (libtorch without CUDA); use gloo or auto");
  EXPECT_EQ(msg.find('\n'), std::string::npos);
}

}  // namespace
}  // namespace ragruss::train
