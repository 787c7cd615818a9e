#pragma once
// `ragruss features`: the frozen vision encoder over every unique frame of a dataset's frame store,
// once. features.h5 (format ragruss.features v1) holds, per frame id (row):
//   cls      (F, D)     float32 or float16 (option `dtype`)   token 0 of hidden state `layer`
//   patches  (F, P, D)  float32 or float16                    tokens 1..P of the same hidden state
// Readers always return float32.
// Work is done in shards under <out>.parts/ (each written atomically), so an interrupted run resumes
// where it stopped; the shards are merged into <out> at the end.
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "ragruss/vision/vision_config.h"

namespace ragruss::features {

inline constexpr const char* kFeaturesFormat = "ragruss.features";
inline constexpr int kFeaturesFormatVersion = 1;

struct FeaturesOptions {
  vision::EncoderOptions encoder;  // precision, layer (-2), batch size
  int shard_frames = 1024;         // frames per resumable shard, >= 1
  std::string dtype = "fp32";      // stored precision: fp32 | fp16 (half the size; ~1e-3 relative rounding)
  std::uint64_t seed = 0;          // weights when --encoder is a YAML architecture (random encoder)
  template <class V>
  void fields(V& v) {
    v("encoder", encoder);
    v("shard_frames", shard_frames, config::at_least(1));
    v("dtype", dtype, config::one_of({"fp32", "fp16"}));
    v("seed", seed);
  }
};

struct FeaturesRequest {
  std::filesystem::path dataset_dir;  // holds frames.h5 (the frame store)
  std::string encoder;                // Hugging Face folder, or a YAML architecture (random weights)
  std::filesystem::path out_file;     // features.h5
  FeaturesOptions options;
  std::int64_t stop_after_shards = -1;  // >= 0: stop (no merge) after that many shards, as a kill would
};

struct FeaturesSummary {
  std::int64_t frames = 0;
  std::int64_t encoded_now = 0;  // frames encoded by this run (less than `frames` after a resume)
  int dim = 0, patches = 0;
  double seconds = 0.0;
  bool complete = false;  // false when stopped by stop_after_shards
};

// The `features` step: writes config.yaml, then the shards and out_file, then manifest.json, all in
// out_file's folder (the manifest only when complete).
FeaturesSummary run_features(const FeaturesRequest& request);

// Reader for features.h5.
class FeatureFile {
 public:
  static FeatureFile open(const std::filesystem::path& path);
  std::int64_t frames() const { return frames_; }
  int dim() const { return dim_; }
  int patches() const { return patches_; }
  int layer() const { return layer_; }
  const std::string& encoder_id() const { return encoder_id_; }
  // (F, D) float32, all frames.
  at::Tensor cls() const;
  // (n, P, D) float32 for the given frame ids.
  at::Tensor patch_tokens(const std::vector<std::int64_t>& frame_ids) const;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  std::int64_t frames_ = 0;
  int dim_ = 0, patches_ = 0, layer_ = -2;
  bool half_ = false;  // stored as float16
  std::string encoder_id_;
};

}  // namespace ragruss::features
