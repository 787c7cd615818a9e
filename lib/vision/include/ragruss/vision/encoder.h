#pragma once
// The frozen vision encoder as the pipeline uses it: a CLIP vision tower loaded from a Hugging Face
// folder (CLIPVisionModel, or a full CLIPModel such as PubMedCLIP: the `vision_model.` weights are
// taken), its preprocessing, and batched inference without autograd returning the CLS and patch
// tokens of one hidden-state layer (default -2: the second-last, before post_layernorm).
#include <ATen/core/Tensor.h>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <vector>

#include "ragruss/vision/vision_config.h"

namespace ragruss::vision {

class ClipVisionTransformerImpl;

struct EncodedImages {
  at::Tensor cls;      // (N, D) float32: token 0 of the chosen hidden state
  at::Tensor patches;  // (N, P, D) float32: tokens 1..P (row-major patch grid)
};

class VisionEncoder {
 public:
  // `dir` holds config.json (vision_config or top level), weights (model.safetensors, a sharded
  // index, or pytorch_model.bin) and optionally preprocessor_config.json. Missing, unexpected or
  // mis-shaped weights are one ragruss::Error naming the folder.
  static VisionEncoder load(const std::filesystem::path& dir, const EncoderOptions& options = {});
  // Seeded random weights (benchmarks; the embedded default before pretraining).
  static VisionEncoder random(const VisionConfig& config, std::uint64_t seed, const EncoderOptions& options = {});

  // pixels (N, C, S, S) float32, preprocessed -> tokens of hidden state `layer` (HF index, negative
  // from the end), computed in batches of options().batch_size without autograd.
  EncodedImages encode(const at::Tensor& pixels, int layer) const;
  EncodedImages encode(const at::Tensor& pixels) const { return encode(pixels, options().layer); }
  // Images as read_image_u8 gives them ((H, W) or (H, W, 3) uint8) -> preprocess -> encode.
  EncodedImages encode_images(const std::vector<at::Tensor>& images_u8, int layer) const;
  // images -> (N, 3, S, S) float32 pixels.
  at::Tensor preprocess(const std::vector<at::Tensor>& images_u8) const;

  const VisionConfig& config() const;
  const PreprocessConfig& preprocess_config() const;
  const EncoderOptions& options() const;
  // "fp32", "bf16 (native)" or "bf16 (emulated)": what the options resolved to on this CPU.
  std::string precision_description() const;
  // The module (for pooled(), training code, state_of()).
  ClipVisionTransformerImpl& model() const;

 private:
  struct Impl;
  explicit VisionEncoder(std::shared_ptr<Impl> impl);
  std::shared_ptr<Impl> impl_;
};

// True when libtorch's bf16 matmul kernels are fast on this CPU (AVX512-BW/VL/DQ, which oneDNN's
// bf16 GEMM requires in libtorch 1.13): compat::cpu_has_fast_bf16, which lib/llm uses too.
bool cpu_has_fast_bf16();

// Writes `model` as a Hugging Face CLIPVisionModel folder that VisionEncoder::load and the
// transformers library read: model.safetensors (float32, "vision_model." names), config.json (the
// config's keys, torch_dtype float32, and the keys of `extra` merged in) and preprocessor_config.json
// (PreprocessConfig::for_image_size). Creates `dir`; each file is written atomically. Returns the
// three files' paths (what a manifest lists as the step's outputs: not the folder, which may hold
// other files, such as a runner's records).
std::vector<std::filesystem::path> write_hf_folder(const std::filesystem::path& dir, ClipVisionTransformerImpl& model,
                                                   const VisionConfig& config,
                                                   const nlohmann::json& extra = nlohmann::json::object());

// `ragruss encode`'s file: safetensors with cls (N, D) and patches (N, P, D) float32, and metadata
// format = kEncodedImagesFormat, format_version (decimal), encoder (its folder, absolute), layer,
// precision (precision_description) and images (a JSON list of the input names, in row order).
inline constexpr const char* kEncodedImagesFormat = "ragruss.encoded_images";
inline constexpr int kEncodedImagesFormatVersion = 1;
// Writes `encoded` (what `encoder` gave for `images` at `layer`) to `out` (a .safetensors name;
// its folder is created), atomically.
void write_encoded_images(const std::filesystem::path& out, const EncodedImages& encoded, const VisionEncoder& encoder,
                          const std::filesystem::path& encoder_dir, int layer, const std::vector<std::string>& images);

}  // namespace ragruss::vision
