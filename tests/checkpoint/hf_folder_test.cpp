#include <gtest/gtest.h>
#include <torch/torch.h>

#include "checkpoint_test_util.h"
#include "ragruss/checkpoint/checkpoint.h"

namespace fs = std::filesystem;

namespace ragruss::checkpoint {
namespace {

using testing::error_of;

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

void write_config(const fs::path& dir) { test::write_text(dir / "config.json", R"({"model_type": "tiny"})"); }

TEST(HfFolder, ClipFixturePrefersSafetensors) {
  RAGRUSS_REQUIRE_SHARED(dir, "fixtures/hf_tiny/clip_vision");
  const HfFolder f = open_hf_folder(dir);
  EXPECT_TRUE(f.safetensors);
  ASSERT_EQ(f.weight_files.size(), 1u);
  EXPECT_EQ(f.weight_files[0].filename(), "model.safetensors");
  EXPECT_EQ(f.config.at("vision_config").at("hidden_size").get<int>(), 64);
  EXPECT_TRUE(f.weight_map.empty());
}

TEST(HfFolder, PrefixSelectsAndStrips) {
  RAGRUSS_REQUIRE_SHARED(dir, "fixtures/hf_tiny/clip_vision");
  const HfFolder f = open_hf_folder(dir);
  const TensorMap all = load_hf_weights(f);
  HfLoadOptions o;
  o.prefix = "vision_model.";
  const TensorMap vision = load_hf_weights(f, o);
  ASSERT_FALSE(vision.empty());
  std::size_t with_prefix = 0;
  for (const auto& [k, t] : all) with_prefix += k.rfind("vision_model.", 0) == 0;
  EXPECT_EQ(vision.size(), with_prefix);
  for (const auto& [k, t] : vision) {
    EXPECT_EQ(k.rfind("vision_model.", 0), std::string::npos) << k;
    EXPECT_TRUE(torch::equal(t, all.at("vision_model." + k))) << k;
  }
  EXPECT_TRUE(vision.count("embeddings.patch_embedding.weight"));
  o.prefix = "no_such_tower.";
  EXPECT_NE(error_of([&] { load_hf_weights(f, o); }).find("no tensor name starts with the prefix 'no_such_tower.'"),
            std::string::npos);
}

TEST(HfFolder, DtypeConvertsFloatingTensorsOnly) {
  RAGRUSS_REQUIRE_SHARED(dir, "fixtures/hf_tiny/clip_vision");
  HfLoadOptions o;
  o.dtype = torch::kBFloat16;
  const TensorMap all = load_hf_weights(open_hf_folder(dir));
  const TensorMap bf = load_hf_weights(open_hf_folder(dir), o);
  ASSERT_EQ(all.size(), bf.size());
  for (const auto& [k, t] : all) {
    if (at::isFloatingType(t.scalar_type())) {
      EXPECT_EQ(bf.at(k).scalar_type(), torch::kBFloat16) << k;
      EXPECT_TRUE(torch::equal(bf.at(k), t.to(torch::kBFloat16))) << k;
    } else {
      EXPECT_EQ(bf.at(k).scalar_type(), t.scalar_type()) << k;
    }
  }
  o.dtype = torch::kLong;
  EXPECT_NE(error_of([&] { load_hf_weights(open_hf_folder(dir), o); }).find("must be a floating dtype"),
            std::string::npos);
}

// A copy of a fixture folder holding only config.json and the .bin files, so .bin is what loads.
fs::path bin_only_copy(const fs::path& fixture, const test::TempDir& dir) {
  const fs::path out = dir / "bin_only";
  fs::create_directories(out);
  for (const auto& e : fs::directory_iterator(fixture)) {
    const std::string name = e.path().filename().string();
    if (name == "config.json" || name.rfind("pytorch_model", 0) == 0) fs::copy_file(e.path(), out / name);
  }
  return out;
}

void expect_identical(const TensorMap& a, const TensorMap& b) {
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [k, t] : a) {
    ASSERT_TRUE(b.count(k)) << k;
    EXPECT_EQ(t.scalar_type(), b.at(k).scalar_type()) << k;
    EXPECT_EQ(t.sizes(), b.at(k).sizes()) << k;
    EXPECT_TRUE(torch::equal(t, b.at(k))) << k;
  }
}

TEST(HfFolder, ShardedLlamaSafetensorsIndex) {
  RAGRUSS_REQUIRE_SHARED(dir, "fixtures/hf_tiny/llama");
  const HfFolder f = open_hf_folder(dir);
  EXPECT_TRUE(f.safetensors);
  ASSERT_EQ(f.weight_files.size(), 2u);
  EXPECT_EQ(f.weight_files[0].filename(), "model-00001-of-00002.safetensors");
  EXPECT_EQ(f.weight_files[1].filename(), "model-00002-of-00002.safetensors");
  const TensorMap all = load_hf_weights(f);
  EXPECT_EQ(all.size(), f.weight_map.size());
  EXPECT_TRUE(all.count("model.layers.1.mlp.down_proj.weight"));
  HfLoadOptions o;
  o.prefix = "model.";
  const TensorMap inner = load_hf_weights(f, o);
  EXPECT_TRUE(inner.count("layers.1.mlp.down_proj.weight"));
  EXPECT_FALSE(inner.count("lm_head.weight"));
}

TEST(HfFolder, ShardedLlamaBinMatchesSafetensorsAfterSkipping) {
  RAGRUSS_REQUIRE_SHARED(dir, "fixtures/hf_tiny/llama");
  test::TempDir tmp;
  const HfFolder bin = open_hf_folder(bin_only_copy(dir, tmp));
  EXPECT_FALSE(bin.safetensors);
  ASSERT_EQ(bin.weight_files.size(), 2u);
  const TensorMap all = load_hf_weights(bin);
  std::size_t inv_freq = 0;
  for (const auto& [k, t] : all) inv_freq += ends_with(k, "rotary_emb.inv_freq");
  EXPECT_GT(inv_freq, 0u) << "the .bin fixture is expected to carry rotary_emb.inv_freq buffers";
  HfLoadOptions o;
  o.skip_suffixes = {"rotary_emb.inv_freq"};
  const TensorMap kept = load_hf_weights(bin, o);
  EXPECT_EQ(kept.size(), all.size() - inv_freq);
  for (const auto& [k, t] : kept) EXPECT_FALSE(ends_with(k, "rotary_emb.inv_freq")) << k;
  expect_identical(kept, load_hf_weights(open_hf_folder(dir), o));
}

TEST(HfFolder, ClipBinMatchesSafetensors) {
  RAGRUSS_REQUIRE_SHARED(dir, "fixtures/hf_tiny/clip_vision");
  const TensorMap st = read_safetensors(dir / "model.safetensors").tensors;
  const TensorMap bin = read_torch_zip(dir / "pytorch_model.bin");
  expect_identical(st, bin);
  test::TempDir tmp;
  HfLoadOptions o;
  o.prefix = "vision_model.";
  o.skip_suffixes = {"position_ids"};
  expect_identical(load_hf_weights(open_hf_folder(dir), o),
                   load_hf_weights(open_hf_folder(bin_only_copy(dir, tmp)), o));
}

TEST(HfFolder, FolderErrors) {
  test::TempDir dir;
  EXPECT_NE(error_of([&] { open_hf_folder(dir / "absent"); }).find("no such directory"), std::string::npos);
  EXPECT_NE(error_of([&] { open_hf_folder(dir.path()); }).find("no config.json"), std::string::npos);
  test::write_text(dir / "config.json", "{not json");
  EXPECT_NE(error_of([&] { open_hf_folder(dir.path()); }).find("invalid JSON"), std::string::npos);
  write_config(dir.path());
  EXPECT_NE(error_of([&] { open_hf_folder(dir.path()); }).find("no weights"), std::string::npos);
}

TEST(HfFolder, IndexErrors) {
  test::TempDir dir;
  write_config(dir.path());
  write_safetensors(dir / "s1.safetensors", {{"a", torch::ones({2})}, {"b", torch::ones({3})}});
  write_safetensors(dir / "s2.safetensors", {{"b", torch::zeros({3})}, {"c", torch::ones({1})}});
  const fs::path index = dir / "model.safetensors.index.json";

  test::write_text(index, R"({"weight_map": {"a": "s1.safetensors", "c": "s9.safetensors"}})");
  EXPECT_NE(error_of([&] { open_hf_folder(dir.path()); }).find("names shard 's9.safetensors', which is missing"),
            std::string::npos);

  test::write_text(index, R"({"weight_map": {"a": "../s1.safetensors"}})");
  EXPECT_NE(error_of([&] { open_hf_folder(dir.path()); }).find("not a plain file name"), std::string::npos);

  test::write_text(index, R"({"metadata": {}})");
  EXPECT_NE(error_of([&] { open_hf_folder(dir.path()); }).find("weight_map"), std::string::npos);

  test::write_text(index, R"({"weight_map": {"a": "s1.safetensors", "b": "s1.safetensors", "c": "s2.safetensors"}})");
  EXPECT_NE(error_of([&] { load_hf_weights(open_hf_folder(dir.path())); }).find("'b' appears in two shards"),
            std::string::npos);

  write_safetensors(dir / "s2.safetensors", {{"c", torch::ones({1})}, {"d", torch::ones({1})}});
  EXPECT_NE(error_of([&] { load_hf_weights(open_hf_folder(dir.path())); }).find("'d' is not in the index"),
            std::string::npos);

  write_safetensors(dir / "s2.safetensors", {{"d", torch::ones({1})}});
  test::write_text(index, R"({"weight_map": {"a": "s1.safetensors", "b": "s1.safetensors", "c": "s2.safetensors",
                                             "d": "s2.safetensors"}})");
  EXPECT_NE(error_of([&] { load_hf_weights(open_hf_folder(dir.path())); }).find("which does not hold it"),
            std::string::npos);

  test::write_text(index, R"({"weight_map": {"a": "s1.safetensors", "b": "s1.safetensors", "d": "s2.safetensors"}})");
  const TensorMap ok = load_hf_weights(open_hf_folder(dir.path()));
  EXPECT_EQ(ok.size(), 3u);
}

}  // namespace
}  // namespace ragruss::checkpoint
