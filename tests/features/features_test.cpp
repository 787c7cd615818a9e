#include <gtest/gtest.h>
#include <torch/torch.h>

#include "ragruss/core/error.h"
#include "ragruss/core/rng.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/demo/h5.h"
#include "ragruss/features/features.h"
#include "ragruss/core/fileio.h"
#include "ragruss/features/pretrain.h"
#include "ragruss/vision/encoder.h"
#include "support/test_support.h"

namespace fs = std::filesystem;
namespace h5 = ragruss::demo::h5;

namespace ragruss::features {
namespace {

// A frame store whose images encode their stage as a bright band at a stage-specific depth.
void write_store(const fs::path& dir, int frames, int stages) {
  fs::create_directories(dir);
  auto f = h5::File::create(dir / "frames.h5");
  f.set_attribute("/", "format", std::string(dataset::kFrameStoreFormat));
  f.set_attribute("/", "format_version", std::int64_t{dataset::kFrameStoreFormatVersion});
  std::vector<std::string> names;
  for (int s = 0; s < stages; ++s) names.push_back("stage " + std::to_string(s + 1));
  f.set_attribute("/", "stage_names", names);
  std::vector<std::uint8_t> images(static_cast<std::size_t>(frames) * 224 * 224);
  std::vector<std::int8_t> split(frames);
  std::vector<std::int32_t> stage(frames);
  Rng rng(1);
  for (int i = 0; i < frames; ++i) {
    stage[i] = 1 + i % stages;
    split[i] = (i % 5 == 4) ? 1 : 0;
    const int band = 20 + 40 * (stage[i] - 1);
    for (int r = 0; r < 224; ++r)
      for (int c = 0; c < 224; ++c) {
        const double base = (r >= band && r < band + 30) ? 200 : 60;
        images[(static_cast<std::size_t>(i) * 224 + r) * 224 + c] = static_cast<std::uint8_t>(std::clamp(base + 25 * rng.normal(), 0.0, 255.0));
      }
  }
  f.write("images", {static_cast<std::uint64_t>(frames), 224, 224}, images);
  f.write("split", {static_cast<std::uint64_t>(frames)}, split);
  f.write("stage", {static_cast<std::uint64_t>(frames)}, stage);
  f.close();
}

void write_tiny_architecture(const fs::path& file) {
  test::write_text(file,
                   "hidden_size: 32\nintermediate_size: 64\nnum_hidden_layers: 2\nnum_attention_heads: 2\n"
                   "image_size: 224\npatch_size: 32\nnum_channels: 3\nhidden_act: quick_gelu\nlayer_norm_eps: 1.0e-5\n");
}

// A 10-frame store, the tiny architecture and a request over them, shards of 4 frames.
FeaturesRequest small_request(const test::TempDir& dir, const std::string& out_name) {
  write_store(dir / "ds", 10, 3);
  write_tiny_architecture(dir / "arch.yaml");
  FeaturesRequest r;
  r.dataset_dir = dir / "ds";
  r.encoder = (dir / "arch.yaml").string();
  r.out_file = dir / out_name;
  r.options.shard_frames = 4;
  return r;
}

TEST(Features, EncodesEveryFrameOnce) {
  torch::set_num_threads(1);
  test::TempDir dir;
  FeaturesRequest r = small_request(dir, "features.h5");
  r.options.seed = 5;
  const auto s = run_features(r);
  EXPECT_EQ(s.frames, 10);
  EXPECT_EQ(s.encoded_now, 10);
  EXPECT_FALSE(fs::exists(dir / "features.h5.parts"));
  const auto ff = FeatureFile::open(r.out_file);
  EXPECT_EQ(ff.frames(), 10);
  EXPECT_EQ(ff.dim(), 32);
  EXPECT_EQ(ff.patches(), 49);
  // Same numbers as the encoder called directly.
  auto enc = vision::VisionEncoder::random(vision::load_vision_config_yaml(dir / "arch.yaml"), 5, r.options.encoder);
  auto store = h5::File::open(dir / "ds" / "frames.h5");
  at::Tensor img = torch::empty({224, 224}, torch::kUInt8);
  store.open_dataset("images").read_rows(7, 1, img.data_ptr<std::uint8_t>());
  const auto direct = enc.encode_images({img}, -2);
  EXPECT_TRUE(torch::allclose(ff.cls()[7], direct.cls[0], 1e-5, 1e-5));
  EXPECT_TRUE(torch::allclose(ff.patch_tokens({7})[0], direct.patches[0], 1e-5, 1e-5));
  EXPECT_THROW(ff.patch_tokens({10}), Error);
}

TEST(Features, ResumeAfterKillEncodesOnlyTheMissingShards) {
  torch::set_num_threads(1);
  test::TempDir dir;
  FeaturesRequest r = small_request(dir, "straight.h5");
  run_features(r);
  r.out_file = dir / "features.h5";
  r.stop_after_shards = 2;
  const auto killed = run_features(r);
  EXPECT_FALSE(killed.complete);
  EXPECT_FALSE(fs::exists(r.out_file)) << "an interrupted run must not leave a finished-looking file";
  r.stop_after_shards = -1;
  const auto resumed = run_features(r);
  EXPECT_TRUE(resumed.complete);
  EXPECT_EQ(resumed.encoded_now, 2);
  EXPECT_TRUE(torch::equal(FeatureFile::open(r.out_file).cls(), FeatureFile::open(dir / "straight.h5").cls()));
  // Shards of another encoder are never reused.
  r.out_file = dir / "other.h5";
  r.stop_after_shards = 1;
  run_features(r);
  r.stop_after_shards = -1;
  r.options.seed = 99;
  EXPECT_EQ(run_features(r).encoded_now, 10);
}

TEST(Features, Fp16StorageHalvesTheFileAndReadsBackAsFloat32) {
  torch::set_num_threads(1);
  test::TempDir dir;
  FeaturesRequest r = small_request(dir, "f32.h5");
  run_features(r);
  r.out_file = dir / "f16.h5";
  r.options.dtype = "fp16";
  run_features(r);
  const auto a = FeatureFile::open(dir / "f32.h5"), b = FeatureFile::open(dir / "f16.h5");
  EXPECT_TRUE(torch::allclose(b.cls(), a.cls(), 2e-3, 2e-3));
  EXPECT_TRUE(torch::allclose(b.patch_tokens({3, 9}), a.patch_tokens({3, 9}), 2e-3, 2e-3));
  EXPECT_EQ(b.cls().scalar_type(), torch::kFloat);
  EXPECT_LT(fs::file_size(dir / "f16.h5"), 0.6 * fs::file_size(dir / "f32.h5"));
  if (test::python_has("h5py")) {
    const auto py = test::run_shell("/usr/bin/python3 -c \"import h5py; f = h5py.File('" + (dir / "f16.h5").string() +
                                    "', 'r'); print(f['cls'].dtype, f['patches'].dtype, f['cls'].shape)\"");
    EXPECT_EQ(py.exit_code, 0) << py.output;
    EXPECT_NE(py.output.find("float16 float16 (10, 32)"), std::string::npos) << py.output;
  }
}

TEST(Features, MissingStoreAndBadEncoderAreClearErrors) {
  test::TempDir dir;
  FeaturesRequest r;
  r.dataset_dir = dir.path();
  r.encoder = (dir / "nope").string();
  r.out_file = dir / "f.h5";
  EXPECT_THROW(run_features(r), Error);
  write_store(dir / "ds", 2, 2);
  r.dataset_dir = dir / "ds";
  try {
    run_features(r);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("nope"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(r.out_file));
}

// A frame store of `frames` frames over 3 stages and the tiny architecture under `dir`; options that
// train on them.
PretrainEncoderOptions tiny_pretraining(const fs::path& dir, int frames) {
  write_store(dir / "ds", frames, 3);
  write_tiny_architecture(dir / "arch.yaml");
  PretrainEncoderOptions o;
  o.architecture = (dir / "arch.yaml").string();
  return o;
}

TEST(PretrainEncoder, LearnsStageFeaturesAndWritesAnHfFolder) {
  torch::set_num_threads(2);
  test::TempDir dir;
  auto o = tiny_pretraining(dir.path(), 60);
  o.epochs = 3;
  o.batch_size = 16;
  o.lr = 2e-3;
  o.probe_steps = 200;
  const auto r = pretrain_encoder(dir / "ds", dir / "enc", o);
  EXPECT_EQ(r.train_frames, 48);
  EXPECT_GT(r.probe_test_accuracy, 0.9);
  EXPECT_TRUE(fs::exists(dir / "enc" / "config.json"));
  EXPECT_TRUE(fs::exists(dir / "enc" / "model.safetensors"));
  // The folder loads as any Hugging Face CLIP vision folder.
  const auto enc = vision::VisionEncoder::load(dir / "enc");
  EXPECT_EQ(enc.config().hidden_size, 32);
  EXPECT_EQ(enc.config().num_hidden_layers, 2);
}

TEST(PretrainEncoder, AugmentationIsSeededAndChangesTraining) {
  torch::set_num_threads(1);
  test::TempDir dir;
  auto o = tiny_pretraining(dir.path(), 24);
  o.epochs = 1;
  o.batch_size = 8;
  o.probe_frames = 8;
  o.probe_steps = 2;
  pretrain_encoder(dir / "ds", dir / "a", o);
  pretrain_encoder(dir / "ds", dir / "b", o);
  o.augment_flip = false;
  o.augment_shift_px = 0;
  o.augment_gain = 0.0;
  pretrain_encoder(dir / "ds", dir / "plain", o);
  const auto bytes = [&](const char* name) { return read_text_file(dir / name / "model.safetensors"); };
  EXPECT_EQ(bytes("a"), bytes("b"));      // same seed, same augmentations, same weights
  EXPECT_NE(bytes("a"), bytes("plain"));  // the augmentations reach the training images
}

}  // namespace
}  // namespace ragruss::features
