#include "ragruss/features/features.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <functional>
#include <nlohmann/json.hpp>

#include "ragruss/checkpoint/checkpoint.h"
#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/rng.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/features/encoder_training.h"
#include "ragruss/h5/h5.h"
#include "ragruss/vision/clip_vision.h"
#include "ragruss/vision/encoder.h"
#include "support/test_support.h"

namespace fs = std::filesystem;
namespace h5 = ragruss::h5;

namespace ragruss::features {
namespace {

// A frame store of `frames` 224 x 224 images, each a bright 30-px band starting at row band(i) over
// Gaussian noise of sd `noise` (seeded), with the given stage names and per-frame stage and split
// (and what `more_columns` writes).
void write_band_store(const fs::path& dir, const std::vector<std::string>& names, int frames,
                      const std::function<int(int)>& stage_of, const std::function<int(int)>& split_of,
                      const std::function<int(int)>& band_of, double noise, std::uint64_t seed,
                      const std::function<void(h5::File&)>& more_columns = {}) {
  fs::create_directories(dir);
  auto f = h5::File::create(dir / "frames.h5");
  f.set_attribute("/", "format", std::string(dataset::kFrameStoreFormat));
  f.set_attribute("/", "format_version", std::int64_t{dataset::kFrameStoreFormatVersion});
  f.set_attribute("/", "stage_names", names);
  std::vector<std::uint8_t> images(static_cast<std::size_t>(frames) * 224 * 224);
  std::vector<std::int8_t> split(frames);
  std::vector<std::int32_t> stage(frames);
  Rng rng(seed);
  for (int i = 0; i < frames; ++i) {
    stage[i] = stage_of(i);
    split[i] = static_cast<std::int8_t>(split_of(i));
    const int band = band_of(i);
    for (int r = 0; r < 224; ++r)
      for (int c = 0; c < 224; ++c) {
        const double base = (r >= band && r < band + 30) ? 200 : 60;
        images[(static_cast<std::size_t>(i) * 224 + r) * 224 + c] =
            static_cast<std::uint8_t>(std::clamp(base + noise * rng.normal(), 0.0, 255.0));
      }
  }
  f.write("images", {static_cast<std::uint64_t>(frames), 224, 224}, images);
  f.write("split", {static_cast<std::uint64_t>(frames)}, split);
  f.write("stage", {static_cast<std::uint64_t>(frames)}, stage);
  if (more_columns) more_columns(f);
  f.close();
}

// A frame store whose images encode their stage as a bright band at a stage-specific depth.
void write_store(const fs::path& dir, int frames, int stages) {
  std::vector<std::string> names;
  for (int s = 0; s < stages; ++s) names.push_back("stage " + std::to_string(s + 1));
  write_band_store(
      dir, names, frames, [&](int i) { return 1 + i % stages; }, [](int i) { return i % 5 == 4 ? 1 : 0; },
      [&](int i) { return 20 + 40 * (i % stages); }, 25.0, 1);
}

void write_tiny_architecture(const fs::path& file) {
  test::write_text(
      file,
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
  // Nor shards encoded with other test-time shifts.
  r.out_file = dir / "shifted.h5";
  r.stop_after_shards = 1;
  run_features(r);
  r.stop_after_shards = -1;
  r.options.encoder.shift_grid = 2;
  EXPECT_EQ(run_features(r).encoded_now, 10);
  EXPECT_FALSE(torch::equal(FeatureFile::open(r.out_file).cls(), FeatureFile::open(dir / "other.h5").cls()));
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
// train on them (quick: one epoch of batch 8 and a token probe).
PretrainEncoderOptions tiny_pretraining(const fs::path& dir, int frames) {
  write_store(dir / "ds", frames, 3);
  write_tiny_architecture(dir / "arch.yaml");
  PretrainEncoderOptions o;
  o.architecture = (dir / "arch.yaml").string();
  return o;
}

PretrainEncoderOptions quick_pretraining(const fs::path& dir, int frames) {
  auto o = tiny_pretraining(dir, frames);
  o.epochs = 1;
  o.batch_size = 8;
  o.probe_frames = 8;
  o.probe_steps = 2;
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
  auto o = quick_pretraining(dir.path(), 24);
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

// Options with the default augmentations (mirror, shift, gain) off, so one other can be checked alone.
PretrainEncoderOptions no_default_augmentation() {
  PretrainEncoderOptions o;
  o.augment_flip = false;
  o.augment_shift_px = 0;
  o.augment_gain = 0.0;
  return o;
}

TEST(PretrainEncoder, DepthGainAugmentationAddsALinearRampToEchoesOnly) {
  PretrainEncoderOptions o = no_default_augmentation();
  o.augment_depth_gain = 40.0;
  double steepest = 0;
  for (std::uint64_t seed = 0; seed < 8; ++seed) {
    // Echoes of 100 everywhere but a black (anechoic) square.
    std::vector<std::uint8_t> img(224 * 224, 100);
    for (int r = 100; r < 120; ++r)
      for (int c = 100; c < 120; ++c) img[r * 224 + c] = 0;
    augment_frame(img.data(), 224, 224, o, Rng(seed));
    const double top = img[0], bottom = img[223 * 224], ramp = bottom - top;
    EXPECT_LE(std::abs(ramp), 40.0 + 1.0) << "seed " << seed;
    EXPECT_NEAR(top + bottom, 200.0, 1.0) << "seed " << seed;  // centred on the image's middle row
    for (int r = 0; r < 224; r += 37)
      EXPECT_NEAR(img[r * 224 + 5], top + ramp * r / 223.0, 1.0)
          << "seed " << seed << " row " << r;  // linear, the same across a row
    EXPECT_EQ(img[110 * 224 + 110], 0) << "black stays black";
    steepest = std::max(steepest, std::abs(ramp));
  }
  EXPECT_GT(steepest, 10.0);  // the ramp is drawn, not zero
}

TEST(PretrainEncoder, ScaleAugmentationZoomsAboutTheFootprintCenter) {
  // A bright disc of radius 20 px centred at row 100, column 112: zoomed by z about (row 0, column
  // 112), its area grows by z^2 and its centroid row by z, so (row + 0.5) / radius stays 100.5 / 20.
  PretrainEncoderOptions o = no_default_augmentation();
  o.augment_scale = 0.2;
  double smallest = 1e9, largest = 0;
  for (std::uint64_t seed = 0; seed < 8; ++seed) {
    std::vector<std::uint8_t> img(224 * 224, 0);
    for (int r = 0; r < 224; ++r)
      for (int c = 0; c < 224; ++c)
        if (std::hypot(r + 0.5 - 100.5, c + 0.5 - 112.0) < 20) img[r * 224 + c] = 200;
    augment_frame(img.data(), 224, 224, o, Rng(seed));
    double mass = 0, row = 0, col = 0;
    for (int r = 0; r < 224; ++r)
      for (int c = 0; c < 224; ++c) {
        mass += img[r * 224 + c];
        row += img[r * 224 + c] * (r + 0.5);
        col += img[r * 224 + c] * (c + 0.5);
      }
    const double radius = std::sqrt(mass / 200.0 / M_PI);
    EXPECT_NEAR(row / mass / radius, 100.5 / 20.0, 0.05) << "seed " << seed;
    EXPECT_NEAR(col / mass, 112.0, 0.3) << "seed " << seed;
    EXPECT_GT(radius, 20.0 * 0.8 - 0.5);
    EXPECT_LT(radius, 20.0 * 1.2 + 0.5);
    smallest = std::min(smallest, radius);
    largest = std::max(largest, radius);
  }
  EXPECT_GT(largest / smallest, 1.1);  // the zoom is drawn per image
  // Off: the image is untouched.
  o.augment_scale = 0.0;
  std::vector<std::uint8_t> img(224 * 224, 7), same(img);
  augment_frame(img.data(), 224, 224, o, Rng(3));
  EXPECT_EQ(img, same);
}

// A frame store whose images show a bright band at one of 4 depths (frame i: depth i % 4; stage 1 for
// the upper two, 2 for the lower two), and a.h5 windows over pairs of them whose stage is the
// direction of the band's move (1 = down, 2 = up): a decision no single frame's stage shows.
void write_motion_dataset(const fs::path& dir, const std::function<void(h5::File&)>& more_columns = {}) {
  write_band_store(
      dir, {"down", "up"}, 60, [](int i) { return i % 4 < 2 ? 1 : 2; }, [](int i) { return i >= 48 ? 1 : 0; },
      [](int i) { return 20 + 50 * (i % 4); }, 20.0, 2, more_columns);
  auto a = h5::File::create(dir / "a.h5");
  a.set_attribute("/", "format", std::string(dataset::kDatasetAFormat));
  a.set_attribute("/", "format_version", std::int64_t{dataset::kDatasetAFormatVersion});
  for (const std::string split : {"train", "test"}) {
    std::vector<std::int64_t> first, last;
    std::vector<std::int32_t> prev, stage;
    const int lo = split == "train" ? 0 : 48, hi = split == "train" ? 48 : 60;
    for (int i = lo; i < hi; ++i)
      for (int j = lo; j < hi; ++j) {
        const int di = i % 4, dj = j % 4;
        if (di == dj || (i / 4 + j / 4) % 3) continue;
        first.push_back(i);
        last.push_back(j);
        prev.push_back(1);
        stage.push_back(dj > di ? 1 : 2);
      }
    a.create_group(split);
    const auto n = static_cast<std::uint64_t>(first.size());
    a.write(split + "/first_frame", {n}, first);
    a.write(split + "/last_frame", {n}, last);
    a.write(split + "/previous_stage", {n}, prev);
    a.write(split + "/stage", {n}, stage);
  }
}

TEST(PretrainEncoder, WindowObjectiveLearnsTheDirectionOfMotion) {
  torch::set_num_threads(2);
  test::TempDir dir;
  write_motion_dataset(dir / "ds");
  write_tiny_architecture(dir / "arch.yaml");
  PretrainEncoderOptions o;
  o.architecture = (dir / "arch.yaml").string();
  o.window_weight = 1.0;
  o.max_windows = 160;
  o.epochs = 12;
  o.batch_size = 32;
  o.lr = 1e-3;
  o.augment_shift_px = 0;
  o.probe_frames = 160;
  o.probe_steps = 300;
  const auto r = pretrain_encoder(dir / "ds", dir / "enc", o);
  EXPECT_EQ(r.train_windows, 160);
  EXPECT_EQ(r.train_frames, 0);
  EXPECT_LT(r.final_loss_of("window"), 0.5 * std::log(2.0));  // well below chance
  EXPECT_GT(r.window_probe_test_accuracy, 0.9);               // the direction is in the frozen feature token
  const auto enc = vision::VisionEncoder::load(dir / "enc");
  EXPECT_EQ(enc.config().hidden_size, 32);
}

// Trains `o` on `dataset` into out/enc, and again without learning (lr 1e-12) into out/still: the term
// `objective` ends well below the untrained head's loss.
void expect_term_learns(const fs::path& dataset, const fs::path& out, PretrainEncoderOptions o,
                        const std::string& objective) {
  const auto trained = pretrain_encoder(dataset, out / "enc", o);
  o.lr = 1e-12;
  const auto untrained = pretrain_encoder(dataset, out / "still", o);
  EXPECT_GT(untrained.final_loss_of(objective), 0.0) << objective;
  EXPECT_LT(trained.final_loss_of(objective), 0.3 * untrained.final_loss_of(objective))
      << objective << ": trained " << trained.final_loss_of(objective) << ", untrained "
      << untrained.final_loss_of(objective);
}

// The dilation term: frame i's lumen area is 20 x 2^(depth / 4) mm^2 (depth i % 4 of the band), so a
// window's target log2(area(I_t) / area(I_t-D)) / 0.5 is half the band's move in depth steps; the term
// learns it from h(I_t) - h(I_t-D). Without the column, or without windows, it is a clear error.
TEST(PretrainEncoder, DilationTermLearnsTheLumenAreaRatioOfAWindow) {
  torch::set_num_threads(2);
  test::TempDir dir;
  const auto areas = [](bool with_area) {
    return [with_area](h5::File& f) {
      f.write("phase", {60}, std::vector<std::int32_t>(60, 0));
      if (!with_area) return;
      std::vector<float> area;
      for (int i = 0; i < 60; ++i) area.push_back(static_cast<float>(20.0 * std::pow(2.0, 0.25 * (i % 4))));
      f.write("lumen_area_mm2", {60}, area);
    };
  };
  write_motion_dataset(dir / "ds", areas(true));
  write_tiny_architecture(dir / "arch.yaml");
  PretrainEncoderOptions o;
  o.architecture = (dir / "arch.yaml").string();
  o.window_weight = 1.0;
  o.dilation_weight = 4.0;
  o.max_windows = 160;
  o.epochs = 8;
  o.batch_size = 32;
  o.lr = 1e-3;
  o.augment_shift_px = 0;
  o.probe_frames = 16;
  o.probe_steps = 2;
  expect_term_learns(dir / "ds", dir.path(), o, "dilation");
  const auto config = nlohmann::json::parse(read_text_file(dir / "enc" / "config.json"));
  EXPECT_EQ(config["ragruss_training"]["dilation_weight"], 4.0);
  EXPECT_EQ(config["ragruss_training"]["dilation_scale"], 0.5);

  write_motion_dataset(dir / "old", areas(false));
  try {
    pretrain_encoder(dir / "old", dir / "enc_old", o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    const std::string m = e.what();
    for (const char* part : {"frames.h5", "lumen_area_mm2", "dilation_weight: 0"})
      EXPECT_NE(m.find(part), std::string::npos) << m;
  }
  EXPECT_FALSE(fs::exists(dir / "enc_old"));
  o.window_weight = 0.0;  // the term reads windows
  EXPECT_NE(test::error_of([&] { pretrain_encoder(dir / "ds", dir / "enc_frames", o); }).find("dilation_weight"),
            std::string::npos);
}

// Every shipped pretrain-encoder config reads as PretrainEncoderOptions (unknown keys are errors); the
// dilation term is on in the ablation's file only.
TEST(PretrainEncoder, ShippedConfigsReadAndOnlyTheAblationHasTheDilationTerm) {
  for (const char* file : {"encoder.yaml", "encoder_finetune.yaml", "encoder_polish.yaml", "encoder_dilation.yaml"}) {
    PretrainEncoderOptions o;
    config::read(config::load_file(test::source_dir() / "configs" / "train" / file), o);
    EXPECT_EQ(o.dilation_weight > 0, std::string(file) == "encoder_dilation.yaml") << file;
    EXPECT_GT(o.window_weight, 0.0) << file;
  }
}

TEST(PretrainEncoder, InitStartsFromAnEncoderFolder) {
  torch::set_num_threads(1);
  test::TempDir dir;
  auto o = quick_pretraining(dir.path(), 24);
  pretrain_encoder(dir / "ds", dir / "first", o);
  // Barely any step: a fine-tuned copy keeps the initial weights; a fresh model of another seed does not.
  o.lr = 1e-12;
  o.weight_decay = 0.0;
  o.seed = 7;
  o.init = (dir / "first").string();
  o.architecture = (dir / "missing.yaml").string();  // ignored: the init folder's architecture wins
  pretrain_encoder(dir / "ds", dir / "tuned", o);
  const auto a = vision::VisionEncoder::load(dir / "first"), b = vision::VisionEncoder::load(dir / "tuned");
  const at::Tensor pixels = torch::rand({2, 3, 224, 224});
  EXPECT_LT((a.encode(pixels).cls - b.encode(pixels).cls).abs().max().item<double>(), 1e-4);
  o.init.clear();
  o.architecture = (dir / "arch.yaml").string();
  pretrain_encoder(dir / "ds", dir / "fresh", o);
  const auto c = vision::VisionEncoder::load(dir / "fresh");
  EXPECT_GT((a.encode(pixels).cls - c.encode(pixels).cls).abs().max().item<double>(), 1e-2);
}

TEST(PretrainEncoder, InitPatchSizeRetrainsTheInitOnAFinerGrid) {
  torch::set_num_threads(1);
  test::TempDir dir;
  auto o = quick_pretraining(dir.path(), 24);
  pretrain_encoder(dir / "ds", dir / "coarse", o);
  o.init = (dir / "coarse").string();
  o.init_patch_size = 16;
  o.lr = 1e-12;  // barely a step: the result is the resized init
  o.weight_decay = 0.0;
  pretrain_encoder(dir / "ds", dir / "fine", o);
  const auto a = vision::VisionEncoder::load(dir / "coarse"), b = vision::VisionEncoder::load(dir / "fine");
  EXPECT_EQ(a.config().patch_size, 32);
  EXPECT_EQ(b.config().patch_size, 16);
  const vision::EncodedImages e = b.encode(torch::rand({2, 3, 224, 224}));
  EXPECT_EQ(e.patches.size(1), 196);
  // Only the embeddings were resized; the transformer layers are the init's.
  const checkpoint::TensorMap sa = checkpoint::state_of(a.model()), sb = checkpoint::state_of(b.model());
  EXPECT_LT(
      (sa.at("encoder.layers.1.mlp.fc1.weight") - sb.at("encoder.layers.1.mlp.fc1.weight")).abs().max().item<double>(),
      1e-6);
  EXPECT_EQ(sb.at("embeddings.position_embedding.weight").size(0), 197);

  o.init.clear();  // a patch size to resize to needs an encoder to resize
  const std::string err = [&] {
    try {
      pretrain_encoder(dir / "ds", dir / "none", o);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  }();
  EXPECT_NE(err.find("init_patch_size: 16 needs an init encoder"), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(dir / "none" / "model.safetensors"));
}

TEST(PretrainEncoder, WindowObjectiveWithoutDatasetAIsAClearError) {
  test::TempDir dir;
  auto o = tiny_pretraining(dir.path(), 12);
  o.window_weight = 1.0;
  EXPECT_THROW(
      {
        try {
          pretrain_encoder(dir / "ds", dir / "enc", o);
        } catch (const Error& e) {
          EXPECT_NE(std::string(e.what()).find("a.h5"), std::string::npos) << e.what();
          throw;
        }
      },
      Error);
  EXPECT_FALSE(fs::exists(dir / "enc" / "model.safetensors"));
  o.window_weight = 0.0;
  o.displacement_weight = 1.0;  // needs windows
  EXPECT_THROW(pretrain_encoder(dir / "ds", dir / "enc", o), Error);
}

// 48 frames (40 training, 8 test) whose bright band's depth is the lumen elongation and gap they
// record, when `with_shape`; all in the forward phase.
void write_shape_store(const fs::path& dir, bool with_shape) {
  const int n = 48;
  auto band = [](int i) { return 10 + 4 * i; };
  write_band_store(
      dir, {"a", "b"}, n, [](int i) { return 1 + i % 2; }, [](int i) { return i >= 40 ? 1 : 0; }, band, 15.0, 3,
      [&](h5::File& f) {
        const auto rows = static_cast<std::uint64_t>(n);
        f.write("phase", {rows}, std::vector<std::int32_t>(n, 0));
        if (!with_shape) return;
        std::vector<std::int32_t> components;
        std::vector<float> elongation, gap;
        for (int i = 0; i < n; ++i) {
          components.push_back(i < n / 2 ? 1 : 2);
          elongation.push_back(static_cast<float>(std::pow(2.0, band(i) / 200.0)));  // log2: band / 200 in [0, 1)
          gap.push_back(i < n / 2 ? 0.0f : static_cast<float>(band(i) / 100.0));
        }
        f.write("lumen_components", {rows}, components);
        f.write("lumen_elongation", {rows}, elongation);
        f.write("lumen_gap_mm", {rows}, gap);
      });
}

TEST(PretrainEncoder, ShapeTermLearnsTheRecordedLumenShape) {
  torch::set_num_threads(2);
  test::TempDir dir;
  write_shape_store(dir / "ds", true);
  write_tiny_architecture(dir / "arch.yaml");
  PretrainEncoderOptions o;
  o.architecture = (dir / "arch.yaml").string();
  o.shape_weight = 4.0;
  o.epochs = 8;
  o.batch_size = 16;
  o.lr = 1e-3;
  o.augment_shift_px = 0;
  o.probe_frames = 8;
  o.probe_steps = 2;
  expect_term_learns(dir / "ds", dir.path(), o, "shape");
  const auto config = nlohmann::json::parse(read_text_file(dir / "enc" / "config.json"));
  EXPECT_EQ(config["ragruss_training"]["shape_weight"], 4.0);
}

TEST(PretrainEncoder, ShapeTermWithoutLumenColumnsIsAClearError) {
  test::TempDir dir;
  write_shape_store(dir / "ds", false);
  write_tiny_architecture(dir / "arch.yaml");
  PretrainEncoderOptions o;
  o.architecture = (dir / "arch.yaml").string();
  o.shape_weight = 1.0;
  try {
    pretrain_encoder(dir / "ds", dir / "enc", o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    const std::string m = e.what();
    for (const char* part : {"frames.h5", "lumen_elongation", "shape_weight: 0"})
      EXPECT_NE(m.find(part), std::string::npos) << m;
  }
  EXPECT_FALSE(fs::exists(dir / "enc"));
}

TEST(PretrainEncoder, BoundaryOffsetsComeFromTheStageCrossingsOfEachSubject) {
  FrameTrack t;
  auto frame = [&](int subject, int scan, int step, int phase, int stage, double z) {
    t.subject.push_back(subject);
    t.scan.push_back(scan);
    t.step.push_back(step);
    t.phase.push_back(phase);
    t.stage.push_back(stage);
    t.position_mm.push_back(z);
  };
  // Subject 0, scan 0: forward through stages 1, 2, 3 (crossings at 1.5 and 3.5), then the return
  // starts with stage 4 (a phase change: no positional crossing) and a rotation frame.
  frame(0, 0, 0, 0, 1, 0.0);
  frame(0, 0, 1, 0, 1, 1.0);
  frame(0, 0, 2, 0, 2, 2.0);
  frame(0, 0, 3, 0, 2, 3.0);
  frame(0, 0, 4, 0, 3, 4.0);
  frame(0, 0, 5, 1, 4, 5.0);
  frame(0, 0, 6, 2, 5, 5.0);
  // Subject 0, scan 1, stored out of order: crosses 1 -> 2 at 1.0.
  frame(0, 1, 1, 0, 2, 1.5);
  frame(0, 1, 0, 0, 1, 0.5);
  // Subject 1: a gap in the steps is no crossing.
  frame(1, 0, 0, 0, 1, 0.0);
  frame(1, 0, 2, 0, 2, 2.0);
  const auto b = boundary_offsets(t, 5, 2.0);
  ASSERT_EQ(b.boundaries, 4);
  ASSERT_EQ(b.offset.size(), t.stage.size() * 4);
  auto at = [&](const std::vector<float>& v, std::size_t frame_row, int k) {
    return v[frame_row * 4 + static_cast<std::size_t>(k)];
  };
  // Boundary 1|2 of subject 0: mean of 1.5 and 1.0 = 1.25.
  EXPECT_FLOAT_EQ(at(b.offset, 0, 0), (0.0 - 1.25) / 2.0);
  EXPECT_FLOAT_EQ(at(b.offset, 2, 0), (2.0 - 1.25) / 2.0);
  EXPECT_FLOAT_EQ(at(b.offset, 4, 0), 1.0f);  // (4 - 1.25) / 2 clipped
  // Boundary 2|3 at 3.5.
  EXPECT_FLOAT_EQ(at(b.offset, 2, 1), -0.75f);
  EXPECT_FLOAT_EQ(at(b.offset, 5, 1), 0.75f);  // return frames are translating too
  EXPECT_FLOAT_EQ(at(b.mask, 5, 1), 1.0f);
  // No crossing of 3|4 (phase change) or 4|5; the rotation frame and subject 1 get nothing.
  for (std::size_t i = 0; i < t.stage.size(); ++i) {
    EXPECT_EQ(at(b.mask, i, 2), 0.0f);
    EXPECT_EQ(at(b.mask, i, 3), 0.0f);
  }
  for (int k = 0; k < 4; ++k) {
    EXPECT_EQ(at(b.mask, 6, k), 0.0f);
    EXPECT_EQ(at(b.mask, 9, k), 0.0f);
    EXPECT_EQ(at(b.mask, 10, k), 0.0f);
  }
  t.scan.pop_back();
  EXPECT_THROW(boundary_offsets(t, 5, 2.0), Error);
}

}  // namespace
}  // namespace ragruss::features
