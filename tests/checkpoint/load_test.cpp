#include <gtest/gtest.h>
#include <torch/torch.h>

#include "checkpoint_test_util.h"
#include "ragruss/checkpoint/checkpoint.h"

namespace ragruss::checkpoint {
namespace {

using testing::error_of;

struct NetImpl : torch::nn::Module {
  NetImpl() {
    fc = register_module("fc", torch::nn::Linear(3, 2));
    norm = register_module("norm", torch::nn::BatchNorm1d(2));
  }
  torch::nn::Linear fc{nullptr};
  torch::nn::BatchNorm1d norm{nullptr};
};
TORCH_MODULE(Net);

TensorMap weights_for_linear() {
  return {{"weight", torch::arange(6, torch::kFloat).reshape({2, 3})}, {"bias", torch::tensor({-1.0f, 1.0f})}};
}

TEST(LoadInto, CopiesMatchingTensorsAndConvertsDtype) {
  torch::nn::Linear lin(3, 2);
  TensorMap w = weights_for_linear();
  w["weight"] = w["weight"].to(torch::kDouble);  // converted to the parameter's float32
  const LoadReport r = load_into(*lin, w);
  EXPECT_TRUE(r.ok());
  EXPECT_EQ(lin->weight.scalar_type(), torch::kFloat);
  EXPECT_TRUE(torch::equal(lin->weight, torch::arange(6, torch::kFloat).reshape({2, 3})));
  EXPECT_TRUE(torch::equal(lin->bias, torch::tensor({-1.0f, 1.0f})));
  EXPECT_TRUE(lin->weight.requires_grad()) << "loading must not change requires_grad";
}

TEST(LoadInto, StrictErrorsNameMissingUnexpectedAndMismatched) {
  torch::nn::Linear lin(3, 2);
  const at::Tensor before = lin->weight.clone();

  TensorMap missing = weights_for_linear();
  missing.erase("bias");
  EXPECT_NE(error_of([&] { load_into(*lin, missing); }).find("1 missing (bias)"), std::string::npos);

  TensorMap unexpected = weights_for_linear();
  unexpected["extra.weight"] = torch::ones({1});
  EXPECT_NE(error_of([&] { load_into(*lin, unexpected); }).find("1 unexpected (extra.weight)"), std::string::npos);

  TensorMap wrong = weights_for_linear();
  wrong["weight"] = torch::ones({3, 3});
  EXPECT_NE(error_of([&] { load_into(*lin, wrong); }).find("weight: file (3, 3) vs module (2, 3)"), std::string::npos);

  EXPECT_TRUE(torch::equal(lin->weight, before)) << "a failed strict load must leave the module unchanged";
}

TEST(LoadInto, NonStrictReportsAndLoadsWhatMatches) {
  torch::nn::Linear lin(3, 2);
  TensorMap w = weights_for_linear();
  w.erase("bias");
  w["other"] = torch::ones({1});
  const LoadReport r = load_into(*lin, w, /*strict=*/false);
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(r.missing, std::vector<std::string>{"bias"});
  EXPECT_EQ(r.unexpected, std::vector<std::string>{"other"});
  EXPECT_TRUE(torch::equal(lin->weight, torch::arange(6, torch::kFloat).reshape({2, 3})));
}

TEST(LoadInto, IgnoreMissingAllowsNamedGaps) {
  torch::nn::Linear lin(3, 2);
  TensorMap w = weights_for_linear();
  w.erase("bias");
  EXPECT_TRUE(load_into(*lin, w, true, {"bias"}).ok());
}

TEST(LoadInto, DescribeShowsFirstNamesAndCounts) {
  LoadReport r;
  for (int i = 0; i < 12; ++i) r.missing.push_back("m" + std::to_string(i));
  const std::string d = r.describe(3);
  EXPECT_NE(d.find("12 missing (m0, m1, m2, ... 9 more)"), std::string::npos) << d;
  EXPECT_EQ(LoadReport{}.describe(), "all names and shapes match");
}

TEST(StateOf, ParametersAndBuffersRoundTripThroughSafetensors) {
  Net a, b;
  {
    torch::NoGradGuard g;
    a->norm->running_mean.fill_(0.5);
    a->norm->running_var.fill_(2.0);
  }
  const TensorMap state = state_of(*a);
  EXPECT_TRUE(state.count("fc.weight"));
  EXPECT_TRUE(state.count("norm.running_mean"));
  EXPECT_TRUE(state.count("norm.num_batches_tracked"));
  EXPECT_EQ(state.size(), a->named_parameters().size() + a->named_buffers().size());
  test::TempDir dir;
  write_safetensors(dir / "net.safetensors", state);
  load_into(*b, read_safetensors(dir / "net.safetensors").tensors);
  for (const auto& [name, t] : state_of(*b)) EXPECT_TRUE(torch::equal(t, state.at(name))) << name;
}

}  // namespace
}  // namespace ragruss::checkpoint
