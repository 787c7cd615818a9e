#include "ragruss/features/features.h"

#include <torch/torch.h>

#include <chrono>

#include "ragruss/core/config.h"
#include "ragruss/core/error.h"
#include "ragruss/core/fileio.h"
#include "ragruss/core/log.h"
#include "ragruss/core/manifest.h"
#include "ragruss/core/progress.h"
#include "ragruss/dataset/dataset.h"
#include "ragruss/h5/h5.h"
#include "ragruss/vision/encoder.h"

namespace fs = std::filesystem;
namespace h5 = ragruss::h5;

namespace ragruss::features {

namespace {

// The encoder and how it was asked to run: shards from another encoder are never mixed in.
std::string encoder_fingerprint(const FeaturesRequest& r, const vision::VisionEncoder& enc) {
  std::string id;
  const fs::path dir = r.encoder;
  if (fs::is_directory(dir)) {
    for (const char* name : {"config.json", "model.safetensors", "pytorch_model.bin"})
      if (fs::exists(dir / name)) id += std::string(name) + ":" + sha256_file(dir / name) + ";";
  } else {
    id += "random:" + sha256_file(dir) + ":seed=" + std::to_string(r.options.seed) + ";";
  }
  id += "layer=" + std::to_string(r.options.encoder.layer) + ";precision=" + enc.precision_description();
  if (r.options.encoder.shift_grid > 1)
    id += ";shifts=" + std::to_string(r.options.encoder.shift_grid) + "x" +
          std::to_string(r.options.encoder.shift_step_px);
  return sha256_hex(id);
}

vision::VisionEncoder load_encoder(const FeaturesRequest& r) {
  const fs::path p = r.encoder;
  if (fs::is_directory(p)) return vision::VisionEncoder::load(p, r.options.encoder);
  RAGRUSS_CHECK_FOUND(fs::is_regular_file(p), "--encoder " << r.encoder << ": no such folder or file");
  RAGRUSS_LOG(warn,
              "--encoder " << r.encoder << " is an architecture, not weights: encoding with seeded random weights");
  return vision::VisionEncoder::random(vision::load_vision_config_yaml(p), r.options.seed, r.options.encoder);
}

void write_shard(const fs::path& path, const std::string& fingerprint, std::int64_t first,
                 const vision::EncodedImages& e) {
  write_atomically(path, [&](const fs::path& tmp) {
    auto f = h5::File::create(tmp);
    f.set_attribute("/", "format", "ragruss.features_shard");
    f.set_attribute("/", "encoder_id", fingerprint);
    f.set_attribute("/", "first_frame", first);
    const auto n = static_cast<std::uint64_t>(e.cls.size(0)), d = static_cast<std::uint64_t>(e.cls.size(1));
    const auto p = static_cast<std::uint64_t>(e.patches.size(1));
    const at::Tensor cls = e.cls.contiguous(), patches = e.patches.contiguous();
    auto dc = f.create_dataset("cls", h5::DType::f32, {n, d});
    dc.write_rows(0, n, cls.data_ptr<float>());
    auto dp = f.create_dataset("patches", h5::DType::f32, {n, p, d});
    dp.write_rows(0, n, patches.data_ptr<float>());
    f.close();
  });
}

bool shard_is_valid(const fs::path& path, const std::string& fingerprint, std::int64_t first, std::int64_t n) {
  if (!fs::exists(path)) return false;
  try {
    auto f = h5::File::open(path);
    return f.attribute_string("/", "encoder_id") == fingerprint && f.attribute_int("/", "first_frame") == first &&
           f.open_dataset("cls").shape().at(0) == static_cast<std::uint64_t>(n);
  } catch (const Error&) {
    return false;
  }
}

// The step's work: the shards, then their merge into r.out_file.
FeaturesSummary encode_features(const FeaturesRequest& r) {
  const auto t0 = std::chrono::steady_clock::now();
  const fs::path store_path = r.dataset_dir / "frames.h5";
  RAGRUSS_CHECK(fs::exists(store_path), r.dataset_dir.string() << ": no frames.h5 (not a ragruss dataset folder?)");
  auto store = h5::File::open(store_path);
  store.require_format(dataset::kFrameStoreFormat, dataset::kFrameStoreFormatVersion);
  auto images = store.open_dataset("images");
  RAGRUSS_CHECK(images.shape().size() == 3 && images.dtype() == h5::DType::u8,
                store_path.string() << ": images: expected (F, H, W) uint8");
  const auto frames = static_cast<std::int64_t>(images.shape()[0]);
  const auto height = static_cast<std::int64_t>(images.shape()[1]),
             width = static_cast<std::int64_t>(images.shape()[2]);

  vision::VisionEncoder encoder = load_encoder(r);
  const std::string fingerprint = encoder_fingerprint(r, encoder);
  const fs::path parts = fs::path(r.out_file.string() + ".parts");
  ensure_output_dir(parts);
  FeaturesSummary summary;
  summary.frames = frames;
  summary.dim = encoder.config().hidden_size;
  summary.patches = encoder.config().num_patches();

  const std::int64_t shard = r.options.shard_frames;
  const std::int64_t shards = (frames + shard - 1) / shard;
  Progress progress("features", static_cast<std::uint64_t>(frames), "frames");
  std::vector<std::uint8_t> buffer;
  for (std::int64_t s = 0; s < shards; ++s) {
    if (r.stop_after_shards >= 0 && s >= r.stop_after_shards) return summary;
    const std::int64_t first = s * shard, n = std::min(shard, frames - first);
    const fs::path shard_path = parts / ("shard_" + std::to_string(s) + ".h5");
    if (shard_is_valid(shard_path, fingerprint, first, n)) {
      progress.tick(static_cast<std::uint64_t>(n));
      continue;
    }
    buffer.resize(static_cast<std::size_t>(n * height * width));
    images.read_rows(static_cast<std::uint64_t>(first), static_cast<std::uint64_t>(n), buffer.data());
    const at::Tensor all = torch::from_blob(buffer.data(), {n, height, width}, torch::kUInt8);
    std::vector<at::Tensor> imgs;
    imgs.reserve(n);
    for (std::int64_t i = 0; i < n; ++i) imgs.push_back(all[i]);
    const auto encoded = encoder.encode_images(imgs, r.options.encoder.layer);
    write_shard(shard_path, fingerprint, first, encoded);
    summary.encoded_now += n;
    progress.tick(static_cast<std::uint64_t>(n));
  }
  progress.finish();

  // Merge the shards into the final file.
  write_atomically(r.out_file, [&](const fs::path& tmp) {
    auto out = h5::File::create(tmp);
    out.set_attribute("/", "format", kFeaturesFormat);
    out.set_attribute("/", "format_version", static_cast<std::int64_t>(kFeaturesFormatVersion));
    out.set_attribute("/", "encoder_id", fingerprint);
    out.set_attribute("/", "encoder", r.encoder);
    out.set_attribute("/", "layer", static_cast<std::int64_t>(r.options.encoder.layer));
    out.set_attribute("/", "precision", encoder.precision_description());
    const auto d = static_cast<std::uint64_t>(summary.dim), p = static_cast<std::uint64_t>(summary.patches);
    const bool half = r.options.dtype == "fp16";
    const h5::DType stored = half ? h5::DType::f16 : h5::DType::f32;
    auto cls = out.create_dataset("cls", stored, {static_cast<std::uint64_t>(frames), d});
    h5::DatasetOptions popt;
    popt.chunk = {1, p, d};
    auto patches = out.create_dataset("patches", stored, {static_cast<std::uint64_t>(frames), p, d}, popt);
    // Copies rows of a shard (float32) into the final dataset, rounded to half when asked.
    auto copy_rows = [&](const h5::Dataset& src, h5::Dataset& dst, std::int64_t first, std::int64_t n,
                         std::int64_t row) {
      at::Tensor rows = torch::empty({n, row}, torch::kFloat);
      src.read_rows(0, static_cast<std::uint64_t>(n), rows.data_ptr<float>());
      if (half) rows = rows.to(torch::kHalf).contiguous();
      dst.write_rows(static_cast<std::uint64_t>(first), static_cast<std::uint64_t>(n), rows.data_ptr());
    };
    for (std::int64_t s = 0; s < shards; ++s) {
      const std::int64_t first = s * shard, n = std::min(shard, frames - first);
      auto in = h5::File::open(parts / ("shard_" + std::to_string(s) + ".h5"));
      copy_rows(in.open_dataset("cls"), cls, first, n, static_cast<std::int64_t>(d));
      copy_rows(in.open_dataset("patches"), patches, first, n, static_cast<std::int64_t>(p * d));
    }
    out.close();
  });
  fs::remove_all(parts);
  summary.complete = true;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return summary;
}

}  // namespace

FeaturesSummary run_features(const FeaturesRequest& r) {
  RunManifest manifest("features", folder_of(r.out_file), r.options.seed);
  manifest.write_config(config::to_yaml(r.options));
  const FeaturesSummary s = encode_features(r);
  if (!s.complete) return s;  // stopped early (stop_after_shards): no manifest, as a kill leaves none
  manifest.add_input(r.dataset_dir / "frames.h5");
  manifest.add_output(r.out_file);
  manifest.info() = {{"frames", s.frames},   {"encoded_now", s.encoded_now},
                     {"dim", s.dim},         {"patches", s.patches},
                     {"seconds", s.seconds}, {"frames_per_second", s.encoded_now / std::max(1e-9, s.seconds)}};
  manifest.finish();
  return s;
}

FeatureFile FeatureFile::open(const fs::path& path) {
  return with_context("reading features " + path.string(), [&] {
    auto f = h5::File::open(path);
    f.require_format(kFeaturesFormat, kFeaturesFormatVersion);
    FeatureFile ff;
    ff.path_ = path;
    auto cls = f.open_dataset("cls");
    auto patches = f.open_dataset("patches");
    RAGRUSS_CHECK(cls.shape().size() == 2 && patches.shape().size() == 3 && cls.shape()[0] == patches.shape()[0] &&
                      cls.shape()[1] == patches.shape()[2],
                  "cls (F, D) and patches (F, P, D) disagree");
    ff.frames_ = static_cast<std::int64_t>(cls.shape()[0]);
    ff.dim_ = static_cast<int>(cls.shape()[1]);
    ff.patches_ = static_cast<int>(patches.shape()[1]);
    ff.layer_ = static_cast<int>(f.attribute_int("/", "layer"));
    RAGRUSS_CHECK(cls.dtype() == patches.dtype() && (cls.dtype() == h5::DType::f32 || cls.dtype() == h5::DType::f16),
                  "cls and patches must both be float32 or both float16");
    ff.half_ = cls.dtype() == h5::DType::f16;
    ff.encoder_id_ = f.attribute_string("/", "encoder_id");
    return ff;
  });
}

at::Tensor FeatureFile::cls() const {
  auto f = h5::File::open(path_);
  at::Tensor out = torch::empty({frames_, dim_}, half_ ? torch::kHalf : torch::kFloat);
  if (frames_) f.open_dataset("cls").read_rows(0, static_cast<std::uint64_t>(frames_), out.data_ptr());
  return out.to(torch::kFloat);
}

at::Tensor FeatureFile::patch_tokens(const std::vector<std::int64_t>& frame_ids) const {
  auto f = h5::File::open(path_);
  auto d = f.open_dataset("patches");
  at::Tensor out =
      torch::empty({static_cast<std::int64_t>(frame_ids.size()), patches_, dim_}, half_ ? torch::kHalf : torch::kFloat);
  for (std::size_t i = 0; i < frame_ids.size(); ++i) {
    RAGRUSS_CHECK(frame_ids[i] >= 0 && frame_ids[i] < frames_, path_.string() << ": frame " << frame_ids[i]
                                                                              << " is not in the features file ("
                                                                              << frames_ << " frames)");
    d.read_rows(static_cast<std::uint64_t>(frame_ids[i]), 1, out[static_cast<std::int64_t>(i)].data_ptr());
  }
  return out.to(torch::kFloat);
}

}  // namespace ragruss::features
