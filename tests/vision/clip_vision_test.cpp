#include "ragruss/vision/clip_vision.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <nlohmann/json.hpp>

#include "fixture.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/vision/encoder.h"

namespace ragruss::vision {
namespace {

namespace fs = std::filesystem;
using test::expected_tensor;
using test::max_abs_diff;

constexpr double kParityTol = 1e-4;

using test::error_of;

// A random-weight tower small enough for quick tests: width 32, 224 px, patch 32.
VisionConfig small_config(int layers) {
  VisionConfig c;
  c.hidden_size = 32;
  c.intermediate_size = 64;
  c.num_hidden_layers = layers;
  c.num_attention_heads = 2;
  return c;
}

// Writes `dir`/config.json from the fixture's with `edit` applied to its vision_config.
void write_edited_config(const fs::path& fixture, const fs::path& dir,
                         const std::function<void(nlohmann::json&)>& edit) {
  nlohmann::json j = nlohmann::json::parse(read_text_file(fixture / "config.json"));
  edit(j["vision_config"]);
  write_file_atomic(dir / "config.json", j.dump(2));
}

void check_parity(const fs::path& folder, const fs::path& fixture) {
  const VisionEncoder enc = VisionEncoder::load(folder);
  const at::Tensor pixels = expected_tensor(fixture, "pixel_values");
  const at::Tensor minus2 = expected_tensor(fixture, "hidden_states_minus2");
  const at::Tensor last = expected_tensor(fixture, "last_hidden_state");

  const EncodedImages a = enc.encode(pixels);  // default layer -2
  ASSERT_EQ(a.cls.sizes(), (at::IntArrayRef{1, 64}));
  ASSERT_EQ(a.patches.sizes(), (at::IntArrayRef{1, 49, 64}));
  EXPECT_EQ(a.cls.scalar_type(), at::kFloat);
  EXPECT_LT(max_abs_diff(a.cls, minus2.select(1, 0)), kParityTol);
  EXPECT_LT(max_abs_diff(a.patches, minus2.narrow(1, 1, 49)), kParityTol);

  const EncodedImages b = enc.encode(pixels, -1);
  EXPECT_LT(max_abs_diff(b.cls, last.select(1, 0)), kParityTol);
  EXPECT_LT(max_abs_diff(b.patches, last.narrow(1, 1, 49)), kParityTol);
  // The two layers really differ (the comparison could not pass with the wrong one).
  EXPECT_GT(max_abs_diff(a.patches, b.patches), 100 * kParityTol);

  c10::InferenceMode guard;
  const at::Tensor pooled = enc.model().pooled(enc.model().hidden_state(pixels, -1));
  EXPECT_LT(max_abs_diff(pooled, expected_tensor(fixture, "pooled_post_layernorm")), kParityTol);
}

TEST(ClipVision, ParityFromSafetensors) {
  RAGRUSS_REQUIRE_SHARED(fixture, test::kClipFixture);
  test::TempDir tmp;
  test::copy_fixture(fixture, tmp / "st", "model.safetensors");
  check_parity(tmp / "st", fixture);
}

TEST(ClipVision, ParityFromPytorchBin) {
  RAGRUSS_REQUIRE_SHARED(fixture, test::kClipFixture);
  test::TempDir tmp;
  test::copy_fixture(fixture, tmp / "bin", "pytorch_model.bin");
  check_parity(tmp / "bin", fixture);
}

TEST(ClipVision, LayerIndexSemantics) {
  RAGRUSS_REQUIRE_SHARED(fixture, test::kClipFixture);
  const VisionEncoder enc = VisionEncoder::load(fixture);
  const at::Tensor pixels = expected_tensor(fixture, "pixel_values");
  auto same = [&](int a, int b) {
    const EncodedImages x = enc.encode(pixels, a), y = enc.encode(pixels, b);
    return x.cls.equal(y.cls) && x.patches.equal(y.patches);
  };
  // 3 layers: hidden_states has 4 entries, 0..3 == -4..-1.
  EXPECT_TRUE(same(3, -1));
  EXPECT_TRUE(same(2, -2));
  EXPECT_TRUE(same(1, -3));
  EXPECT_TRUE(same(0, -4));
  EXPECT_FALSE(same(1, 2));
  // hidden_states[0] is pre_layrnorm(embeddings), before any layer.
  {
    c10::InferenceMode guard;
    auto& m = enc.model();
    const at::Tensor h0 = m.pre_layrnorm->forward(m.embeddings->forward(pixels));
    const EncodedImages e0 = enc.encode(pixels, 0);
    EXPECT_LT(max_abs_diff(e0.cls, h0.select(1, 0)), 1e-6);
    EXPECT_LT(max_abs_diff(e0.patches, h0.narrow(1, 1, 49)), 1e-6);
  }
  for (int bad : {4, -5, 100}) {
    const std::string e = error_of([&] { enc.encode(pixels, bad); });
    EXPECT_NE(e.find("layer " + std::to_string(bad) + " is out of range"), std::string::npos) << e;
  }
}

TEST(ClipVision, BatchesGiveTheSameTokensAsSingleImages) {
  RAGRUSS_REQUIRE_SHARED(fixture, test::kClipFixture);
  EncoderOptions o;
  o.batch_size = 2;
  const VisionEncoder enc = VisionEncoder::load(fixture, o);
  const at::Tensor p = expected_tensor(fixture, "pixel_values");
  const at::Tensor batch = at::cat({p, p.flip({3}), p * 0.5, p.flip({2}), p}, 0);  // 5 images, 3 chunks
  const EncodedImages all = enc.encode(batch);
  ASSERT_EQ(all.cls.size(0), 5);
  for (int i = 0; i < 5; ++i) {
    const EncodedImages one = enc.encode(batch.narrow(0, i, 1));
    EXPECT_LT(max_abs_diff(one.cls, all.cls.narrow(0, i, 1)), 1e-5) << i;
    EXPECT_LT(max_abs_diff(one.patches, all.patches.narrow(0, i, 1)), 1e-5) << i;
  }
  EXPECT_LT(max_abs_diff(all.patches[0], all.patches[4]), 1e-5);  // same image, other chunk
}

TEST(ClipVision, Bf16IsCloseToFp32) {
  RAGRUSS_REQUIRE_SHARED(fixture, test::kClipFixture);
  const at::Tensor pixels = expected_tensor(fixture, "pixel_values");
  const at::Tensor minus2 = expected_tensor(fixture, "hidden_states_minus2");
  const double scale = minus2.abs().max().item<double>();
  for (const char* matmul : {"emulated", "native"}) {
    EncoderOptions o;
    o.precision = "bf16";
    o.bf16_matmul = matmul;
    const VisionEncoder enc = VisionEncoder::load(fixture, o);
    const EncodedImages e = enc.encode(pixels);
    EXPECT_EQ(e.patches.scalar_type(), at::kFloat);
    const double err =
        std::max(max_abs_diff(e.cls, minus2.select(1, 0)), max_abs_diff(e.patches, minus2.narrow(1, 1, 49)));
    // bf16 has 8 significant bits: a few percent of the range, but not fp32-exact either.
    EXPECT_LT(err, 0.05 * scale) << matmul;
    EXPECT_GT(err, 1e-6) << matmul << ": bf16 rounding did not happen";
  }
}

TEST(ClipVision, Fp16AndUnknownPrecisionsAreRejected) {
  const VisionConfig c = small_config(1);
  EncoderOptions o;
  o.precision = "fp16";  // no fp16 GELU/LayerNorm/softmax kernels on CPU
  EXPECT_NE(error_of([&] { VisionEncoder::random(c, 1, o); }).find("precision \"fp16\" is not one of: fp32, bf16"),
            std::string::npos);
  o.precision = "bf16";
  o.bf16_matmul = "fast";
  EXPECT_NE(error_of([&] { VisionEncoder::random(c, 1, o); }).find("bf16_matmul"), std::string::npos);
  o.bf16_matmul = "emulated";
  EXPECT_EQ(VisionEncoder::random(c, 1, o).precision_description().rfind("bf16 (emulated", 0), 0u);
  auto doc = config::load_string("precision: fp16\n", "enc.yaml");
  EXPECT_NE(error_of([&] { config::read(doc, o); }).find("enc.yaml: precision: \"fp16\" is not one of"),
            std::string::npos);
}

TEST(ClipVision, ShapeMismatchIsOneClearError) {
  RAGRUSS_REQUIRE_SHARED(fixture, test::kClipFixture);
  test::TempDir tmp;
  test::copy_fixture(fixture, tmp.path(), "model.safetensors");
  write_edited_config(fixture, tmp.path(), [](nlohmann::json& v) { v["intermediate_size"] = 128; });
  const std::string e = error_of([&] { VisionEncoder::load(tmp.path()); });
  EXPECT_NE(e.find("loading vision encoder " + tmp.path().string()), std::string::npos) << e;
  EXPECT_NE(e.find("encoder.layers.0.mlp.fc1.weight"), std::string::npos) << e;
  EXPECT_EQ(e.find('\n'), std::string::npos) << e;
}

TEST(ClipVision, UnsupportedActivationIsAClearError) {
  RAGRUSS_REQUIRE_SHARED(fixture, test::kClipFixture);
  test::TempDir tmp;
  test::copy_fixture(fixture, tmp.path(), "model.safetensors");
  write_edited_config(fixture, tmp.path(), [](nlohmann::json& v) { v["hidden_act"] = "swish"; });
  const std::string e = error_of([&] { VisionEncoder::load(tmp.path()); });
  EXPECT_NE(e.find("hidden_act \"swish\" is not supported"), std::string::npos) << e;
  EXPECT_NE(e.find("config.json"), std::string::npos) << e;
}

TEST(ClipVision, MissingWeightsAreAClearError) {
  RAGRUSS_REQUIRE_SHARED(fixture, test::kClipFixture);
  test::TempDir tmp;
  test::copy_fixture(fixture, tmp.path(), "model.safetensors");
  write_edited_config(fixture, tmp.path(), [](nlohmann::json& v) { v["num_hidden_layers"] = 4; });
  const std::string e = error_of([&] { VisionEncoder::load(tmp.path()); });
  EXPECT_NE(e.find("encoder.layers.3"), std::string::npos) << e;
}

TEST(VisionConfig, ReadsVisionConfigSectionOrTopLevel) {
  const auto full = nlohmann::json::parse(R"({"model_type": "clip", "vision_config": {"hidden_size": 64,
      "intermediate_size": 256, "num_hidden_layers": 3, "num_attention_heads": 4, "patch_size": 16,
      "hidden_act": "gelu", "layer_norm_eps": 1e-6, "dropout": 0.0}})");
  const VisionConfig a = vision_config_from_json(full, "a/config.json");
  EXPECT_EQ(a.hidden_size, 64);
  EXPECT_EQ(a.patch_size, 16);
  EXPECT_EQ(a.num_patches(), 196);
  EXPECT_EQ(a.hidden_act, "gelu");
  EXPECT_DOUBLE_EQ(a.layer_norm_eps, 1e-6);
  EXPECT_EQ(a.image_size, 224);  // HF default where the file is silent
  const auto top = nlohmann::json::parse(R"({"model_type": "clip_vision_model", "hidden_size": 32,
      "num_attention_heads": 2, "num_hidden_layers": 1})");
  const VisionConfig b = vision_config_from_json(top, "b/config.json");
  EXPECT_EQ(b.hidden_size, 32);
  EXPECT_EQ(b.intermediate_size, 3072);
}

TEST(VisionConfig, BadConfigsNameFileAndKey) {
  auto err = [](const std::string& text) {
    return error_of([&] { vision_config_from_json(nlohmann::json::parse(text), "m/config.json"); });
  };
  EXPECT_NE(err(R"({"model_type": "llama"})").find("m/config.json: no vision tower config"), std::string::npos);
  EXPECT_NE(err(R"({"vision_config": {"hidden_size": "wide"}})")
                .find("m/config.json: vision_config.hidden_size: expected an integer"),
            std::string::npos)
      << err(R"({"vision_config": {"hidden_size": "wide"}})");
  EXPECT_NE(err(R"({"vision_config": {"hidden_size": 100, "num_attention_heads": 3}})").find("not divisible"),
            std::string::npos);
  EXPECT_NE(err(R"({"vision_config": {"model_type": "siglip_vision_model"}})").find("is not a CLIP vision model"),
            std::string::npos);
}

TEST(VisionConfig, ShippedTinyConfigIsStrictYaml) {
  const VisionConfig c = load_vision_config_yaml(test::source_dir() / "configs/models/tiny.yaml");
  EXPECT_EQ(c.image_size, 224);
  EXPECT_EQ(c.num_patches(), 49);
  EXPECT_EQ(c.hidden_act, "quick_gelu");
  test::TempDir tmp;
  test::write_text(tmp / "bad.yaml", "hidden_size: 64\nhiden_act: gelu\n");
  const std::string e = error_of([&] { load_vision_config_yaml(tmp / "bad.yaml"); });
  EXPECT_NE(e.find("hiden_act: unknown key"), std::string::npos) << e;
}

TEST(ClipVision, RandomEncoderIsSeededAndHasHfNames) {
  const VisionConfig c = small_config(2);
  const VisionEncoder a = VisionEncoder::random(c, 7), b = VisionEncoder::random(c, 7), d = VisionEncoder::random(c, 8);
  const at::Tensor pixels = at::randn({2, 3, 224, 224});
  EXPECT_TRUE(a.encode(pixels).patches.equal(b.encode(pixels).patches));
  EXPECT_FALSE(a.encode(pixels).patches.equal(d.encode(pixels).patches));
  const checkpoint::TensorMap state = checkpoint::state_of(a.model());
  for (const char* key :
       {"embeddings.class_embedding", "embeddings.patch_embedding.weight", "embeddings.position_embedding.weight",
        "pre_layrnorm.weight", "encoder.layers.1.self_attn.out_proj.bias", "encoder.layers.0.mlp.fc2.weight",
        "encoder.layers.0.layer_norm2.bias", "post_layernorm.weight"})
    EXPECT_EQ(state.count(key), 1u) << key;
  EXPECT_EQ(state.size(), 3u + 2u + 2u + 2 * 16u);  // embeddings, two norms, 16 per layer
  EXPECT_EQ(state.count("embeddings.patch_embedding.bias"), 0u);
}

TEST(ClipVision, TokensCanFeedTrainingCode) {
  const VisionConfig c = small_config(1);
  const EncodedImages e = VisionEncoder::random(c, 1).encode(at::randn({3, 3, 224, 224}));
  EXPECT_FALSE(e.cls.is_inference());
  EXPECT_TRUE(e.cls.is_contiguous());
  EXPECT_TRUE(e.patches.is_contiguous());
  const at::Tensor w = at::randn({4, 32}).requires_grad_(true);
  at::linear(e.cls, w).sum().backward();  // saving an inference tensor for backward would throw
  EXPECT_TRUE(w.grad().defined());
}

TEST(ClipVision, WrongPixelShapeIsAClearError) {
  const VisionConfig c = small_config(1);
  const VisionEncoder enc = VisionEncoder::random(c, 1);
  const std::string e = error_of([&] { enc.encode(at::zeros({1, 3, 200, 200})); });
  EXPECT_NE(e.find("expected pixels of shape (B, 3, 224, 224)"), std::string::npos) << e;
  EXPECT_NE(error_of([&] { enc.encode(at::zeros({1, 3, 224, 224}, at::kDouble)); }).find("float32"), std::string::npos);
}

TEST(ClipVision, ResizedPatchGridSeesEachPatchMagnifiedToTheOldSize) {
  namespace F = torch::nn::functional;
  torch::NoGradGuard no_grad;
  const VisionConfig coarse = small_config(2);
  VisionConfig fine = coarse;
  fine.patch_size = 16;
  ClipVisionTransformer a(coarse), b(fine);
  a->init_random(3);
  b->init_random(4);
  // A position grid that ramps along x in channel 0, to check the interpolation against its formula.
  at::Tensor pos = a->embeddings->position_embedding->weight;
  for (int64_t i = 0; i < 49; ++i) pos[1 + i][0] = static_cast<double>(i % 7);
  load_resized_patch_grid(*b, *a);

  // The transformer is copied as is.
  const checkpoint::TensorMap sa = checkpoint::state_of(*a), sb = checkpoint::state_of(*b);
  for (const auto& [key, t] : sa)
    if (key.rfind("embeddings.patch", 0) != 0 && key.rfind("embeddings.position", 0) != 0)
      EXPECT_TRUE(t.equal(sb.at(key))) << key;
  // A 16 px patch's token is the old embedding of that patch resized to 32 px (bilinear).
  const at::Tensor pixels = at::randn({1, 3, 224, 224});
  const at::Tensor tokens =
      (b->embeddings->forward(pixels) - b->embeddings->position_embedding->weight).narrow(1, 1, 196)[0];  // (196, D)
  const at::Tensor patches = pixels.reshape({3, 14, 16, 14, 16}).permute({1, 3, 0, 2, 4}).reshape({196, 3, 16, 16});
  const at::Tensor magnified = F::interpolate(
      patches,
      F::InterpolateFuncOptions().size(std::vector<int64_t>{32, 32}).mode(torch::kBilinear).align_corners(false));
  const at::Tensor reference =
      at::linear(magnified.reshape({196, 3 * 32 * 32}), a->embeddings->patch_embedding->weight.reshape({32, -1}));
  EXPECT_LT(max_abs_diff(tokens, reference), 1e-4);
  // Positions: CLS kept; the 7 x 7 grid sampled at the 14 x 14 grid's centres (clamped at the edges).
  const at::Tensor pb = b->embeddings->position_embedding->weight;
  ASSERT_EQ(pb.size(0), 197);
  EXPECT_TRUE(pb[0].equal(pos[0]));
  for (int64_t x = 0; x < 14; ++x) {
    const double expected = std::clamp((x + 0.5) / 2.0 - 0.5, 0.0, 6.0);
    EXPECT_NEAR(pb[1 + 5 * 14 + x][0].item<double>(), expected, 1e-5) << x;
  }
  // Anything but the patch size differing is refused.
  VisionConfig wider = fine;
  wider.hidden_size = 64;
  ClipVisionTransformer c(wider);
  EXPECT_NE(error_of([&] { load_resized_patch_grid(*c, *a); }).find("differ in more than patch_size"),
            std::string::npos);
}

TEST(ClipVision, ShiftAveragingIsTheMeanOverShiftedImages) {
  const VisionConfig c = small_config(2);
  EncoderOptions o;
  EXPECT_EQ(o.shift_offsets_px(), std::vector<int>{0});
  o.shift_grid = 4;
  o.shift_step_px = 8;
  EXPECT_EQ(o.shift_offsets_px(), (std::vector<int>{-12, -4, 4, 12}));
  o.shift_grid = 3;
  o.shift_step_px = 10;
  EXPECT_EQ(o.shift_offsets_px(), (std::vector<int>{-10, 0, 10}));
  o.shift_grid = 2;
  o.shift_step_px = 16;
  ASSERT_EQ(o.shift_offsets_px(), (std::vector<int>{-8, 8}));
  const VisionEncoder plain = VisionEncoder::random(c, 3), averaged = VisionEncoder::random(c, 3, o);

  // Reference: each uint8 image moved by (dy, dx) with black filling in, encoded as is, averaged.
  std::vector<at::Tensor> images;
  for (int i = 0; i < 3; ++i) images.push_back(at::randint(1, 256, {224, 224}, at::kByte));
  auto moved = [](const at::Tensor& img, int dy, int dx) {
    at::Tensor out = at::zeros_like(img);
    for (int64_t y = 0; y < 224; ++y)
      for (int64_t x = 0; x < 224; ++x)
        if (y - dy >= 0 && y - dy < 224 && x - dx >= 0 && x - dx < 224) out[y][x] = img[y - dy][x - dx];
    return out;
  };
  at::Tensor cls = at::zeros({3, 32}), patches = at::zeros({3, 49, 32});
  for (int dy : {-8, 8})
    for (int dx : {-8, 8}) {
      std::vector<at::Tensor> view;
      for (const auto& img : images) view.push_back(moved(img, dy, dx));
      const EncodedImages e = plain.encode_images(view, -2);
      cls += e.cls / 4;
      patches += e.patches / 4;
    }
  const EncodedImages got = averaged.encode_images(images, -2);
  EXPECT_LT(max_abs_diff(got.cls, cls), 1e-5);
  EXPECT_LT(max_abs_diff(got.patches, patches), 1e-5);
  EXPECT_GT(max_abs_diff(got.cls, plain.encode_images(images, -2).cls), 1e-3);  // the views do differ

  o.shift_grid = 8;
  o.shift_step_px = 32;  // +-112 px: half the image
  const std::string e = error_of([&] { VisionEncoder::random(c, 3, o).encode(at::zeros({1, 3, 224, 224})); });
  EXPECT_NE(e.find("shift_grid 8 x shift_step_px 32 shifts images by up to 112 px"), std::string::npos) << e;
  auto doc = config::load_string("shift_grid: 0\n", "enc.yaml");
  EXPECT_NE(error_of([&] { config::read(doc, o); }).find("enc.yaml: shift_grid"), std::string::npos);
}

}  // namespace
}  // namespace ragruss::vision
